"""Shared plumbing of the benchmark scripts: settings from the command line, versions,
atomic result files, the MPE2 reference env of the throughput benchmarks (:func:`spread_env`).

Each benchmark declares a dataclass of settings whose fields carry a docstring (a string
literal right after the field); :func:`parse_settings` turns it into an argparse parser, so
``--help`` explains every field.  The settings parser, :func:`versions` and :func:`table` are
the library's (:mod:`solvers.settings`: the installed ``ballsort`` command uses them too) and
re-exported here.
"""

from __future__ import annotations

from pathlib import Path

from solvers.settings import field_docs, parse_settings, table, versions  # noqa: F401 - re-exported
from sortenv._io import atomic_write, jsonable, write_json_atomic  # noqa: F401 - re-exported


def save_png_atomic(fig, path) -> Path:
    """Save a matplotlib figure through a temporary file and ``os.replace``."""
    return atomic_write(path, lambda fh: fig.savefig(fh, dpi=110, bbox_inches="tight", format="png"), binary=True,
                        suffix=".tmp.png")


def goal(name: str, value: float, target: float, *, higher_is_better: bool, unit: str = "") -> dict:
    """A goal line: met or missed, and by how much (as a ratio to the target)."""
    met = value >= target if higher_is_better else value <= target
    ratio = (value / target) if target else float("inf")
    return {"goal": name, "value": value, "target": target, "met": bool(met), "ratio_to_target": ratio,
            "unit": unit, "higher_is_better": higher_is_better}


def goal_lines(goals: list[dict]) -> str:
    out = []
    for g in goals:
        cmp = ">=" if g["higher_is_better"] else "<="
        state = "MET" if g["met"] else "MISSED"
        extra = "" if g["met"] else f" (value is {g['ratio_to_target']:.3g}x the target)"
        out.append(f"[{state}] {g['goal']}: {g['value']:.4g}{g['unit']} (goal {cmp} {g['target']:.4g}{g['unit']}){extra}")
    return "\n".join(out)


def settings_key(cfg, *, ignore: tuple[str, ...] = ()) -> str:
    """A short hash of the settings dataclass ``cfg`` but the fields in ``ignore`` (those that do not
    change a finished record: output folder, --fresh, worker counts...), to resume only matching records."""
    import dataclasses
    import hashlib
    import json

    keep = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ignore}
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=list).encode()).hexdigest()[:16]


def cached_references(path, key: str, make, *, log=print, what: str = "the reference agents' runs are") -> dict:
    """``make()`` (the reference agents' record, JSON), read back from ``path`` instead when that
    file was written with the same ``key``; written atomically otherwise.  The record is returned as
    read back from the file, so a fresh run and a resumed one see the same types."""
    import json

    path = Path(path)
    try:
        saved = json.loads(path.read_text())
        if saved.get("key") == key:
            log(f"resuming: {what} read back from {path.name}")
            return saved["references"]
    except (OSError, json.JSONDecodeError, AttributeError):
        pass
    write_json_atomic(path, {"key": key, "references": make()})
    return json.loads(path.read_text())["references"]


def spread_env():
    """``(name, module)`` of the newest ``simple_spread_v<N>`` that the installed mpe2 has."""
    import importlib
    import pkgutil
    import re

    try:
        import mpe2
    except ImportError as exc:
        raise RuntimeError("the throughput benchmark compares with MPE2's simple_spread, and mpe2 is not installed: "
                           "pip install 'ballsort[bench]'") from exc
    found = sorted((int(m.group(1)), m.group(0)) for m in (re.fullmatch(r"simple_spread_v(\d+)", i.name)
                                                         for i in pkgutil.iter_modules(mpe2.__path__)) if m)
    if not found:
        raise RuntimeError(f"mpe2 {getattr(mpe2, '__version__', '?')} has no simple_spread_v<N> module: "
                           "the comparison this benchmark promises cannot be made")
    name = found[-1][1]
    return name, importlib.import_module(f"mpe2.{name}")
