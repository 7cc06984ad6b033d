"""Top-down 2-D drawings and text views of a discrete scene, shared by the discrete envs."""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from sortenv.task import EXTENDED, Task

__all__ = ["color_rgb", "draw_scene", "text_scene"]

_NAMED = {
    "red": (220, 40, 40), "green": (40, 170, 60), "blue": (50, 90, 220), "yellow": (235, 200, 30),
    "orange": (245, 140, 20), "purple": (140, 60, 180), "white": (245, 245, 245), "black": (20, 20, 20),
    "cyan": (40, 200, 210), "magenta": (210, 50, 160), "brown": (130, 80, 40), "pink": (250, 150, 190),
}
ROBOT_RGB = ((60, 60, 200), (230, 120, 0))  # expert, learner
#: colors of the robots of a larger team (:mod:`sortenv.crowd`): the experts in blues, the learner orange
CROWD_RGB = ((60, 60, 200), (40, 150, 190), (120, 60, 170), (20, 100, 90), (90, 90, 140), (230, 120, 0))
W, H = 480, 320


def color_rgb(name: str) -> tuple[int, int, int]:
    """RGB of a ball color name (a stable made-up color for names not in the palette)."""
    if name in _NAMED:
        return _NAMED[name]
    h = zlib.crc32(name.encode())
    return (64 + h % 160, 64 + (h >> 8) % 160, 64 + (h >> 16) % 160)


def _rect(img, x0, y0, x1, y1, rgb):
    img[max(y0, 0):max(y1, 0), max(x0, 0):max(x1, 0)] = rgb


def _disc(img, cx, cy, r, rgb):
    y, x = np.ogrid[:img.shape[0], :img.shape[1]]
    img[(x - cx) ** 2 + (y - cy) ** 2 <= r * r] = rgb


def _ring(img, cx, cy, r, width, rgb):
    y, x = np.ogrid[:img.shape[0], :img.shape[1]]
    d2 = (x - cx) ** 2 + (y - cy) ** 2
    img[(d2 <= r * r) & (d2 >= (r - width) ** 2)] = rgb


def _anchor(task: Task, loc: int) -> tuple[int, int]:
    """Pixel position where a robot stands at location ``loc``."""
    if loc == task.HOME:
        return 40, H // 2
    if loc == task.TABLE:
        return W // 2, 120
    b = loc - 2
    return _bin_x(task, b), H - 95


def _bin_x(task: Task, b: int) -> int:
    return int((b + 1) * W / (task.n_colors + 1))


def _balls_grid(img, task, counts, x0, y0, cols, r):
    k = 0
    for c, n in enumerate(counts):
        for _ in range(int(n)):
            cx = x0 + (k % cols) * (2 * r + 3) + r
            cy = y0 + (k // cols) * (2 * r + 3) + r
            _disc(img, cx, cy, r, color_rgb(task.colors[c]))
            k += 1


def draw_scene(task: Task, robots: Sequence[tuple[int, int, int]], left: Sequence[int],
               bins: np.ndarray, floor: Sequence[int], locked: bool | Sequence[bool] = False) -> np.ndarray:
    """RGB ``(H, W, 3)`` uint8 drawing: the table with its balls (top), one bin per color
    (bottom, outlined in its color, holding the balls sorted into it), the robots as discs
    (blue: expert, orange: learner) with the arm as a bar when extended and the held ball
    in the middle, and lost balls on the floor at the left edge.  ``locked``: whether the arms are locked
    (one flag for every robot, or one per robot); more than two robots stand side by side, the
    experts in blues and the learner, the last, orange."""
    img = np.full((H, W, 3), 225, dtype=np.uint8)
    # table
    _rect(img, W // 2 - 90, 10, W // 2 + 90, 80, (150, 105, 60))
    _balls_grid(img, task, left, W // 2 - 82, 16, 11, 6)
    # bins
    for b in range(task.n_colors):
        bx = _bin_x(task, b)
        _rect(img, bx - 45, H - 65, bx + 45, H - 5, color_rgb(task.colors[b]))
        _rect(img, bx - 40, H - 60, bx + 40, H - 10, (250, 250, 250))
        _balls_grid(img, task, bins[:, b], bx - 37, H - 57, 6, 5)
    # floor
    _balls_grid(img, task, floor, 4, H - 60, 2, 4)
    # robots
    n = len(robots)
    offsets = ((-28, 0), (28, 0)) if n == 2 else tuple((round(36 * (i - (n - 1) / 2)), 0) for i in range(n))
    palette = ROBOT_RGB if n <= 2 else CROWD_RGB[: n - 1] + CROWD_RGB[-1:]
    flags = [bool(locked)] * n if isinstance(locked, (bool, np.bool_)) else [bool(x) for x in locked]
    for i, (loc, arm, held) in enumerate(robots):
        ax, ay = _anchor(task, int(loc))
        cx, cy = ax + offsets[i][0], ay + offsets[i][1]
        rgb = palette[i]
        if arm == EXTENDED:
            up = -1 if loc == task.TABLE else 1
            _rect(img, cx - 3, min(cy, cy + up * 32), cx + 3, max(cy, cy + up * 32), (90, 90, 90))
        _disc(img, cx, cy, 16, rgb)
        if held:
            _disc(img, cx, cy, 7, color_rgb(task.colors[int(held) - 1]))
        if flags[i]:
            _ring(img, cx, cy, 20, 3, (0, 0, 0))
    return img


def text_scene(task: Task, robots: Sequence[tuple[int, int, int]], left: Sequence[int],
               bins: np.ndarray, floor: Sequence[int], locked: bool | Sequence[bool] = False,
               names: Sequence[str] = ("robot",)) -> str:
    """Plain-text view of the same scene (``locked`` as :func:`draw_scene`'s)."""
    flags = [bool(locked)] * len(robots) if isinstance(locked, (bool, np.bool_)) else [bool(x) for x in locked]
    lines = ["table: " + ", ".join(f"{n} {c}" for c, n in zip(task.colors, left))]
    for name, (loc, arm, held), lock in zip(names, robots, flags):
        lines.append(f"{name}: at {task.locations[loc]}, arm {task.arm_positions[arm]}, "
                     f"holding {task.held_items[held]}" + (" (arms locked)" if lock else ""))
    for b, col in enumerate(task.colors):
        lines.append(f"bin_{col}: " + ", ".join(f"{int(n)} {c}" for c, n in zip(task.colors, bins[:, b])))
    if any(floor):
        lines.append("floor: " + ", ".join(f"{int(n)} {c}" for c, n in zip(task.colors, floor)))
    return "\n".join(lines) + "\n"
