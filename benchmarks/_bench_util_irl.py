"""Plumbing shared by ``irl_accuracy`` and ``solver_speed``: settings from the command line,
versions, atomic JSON, tables, goal lines.

A benchmark declares a dataclass of settings whose fields each carry a docstring (a string
literal right after the field); :func:`parse_settings` builds the argparse parser from it,
so ``--help`` explains every field.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import os
import platform
import tempfile
import textwrap
import typing
from pathlib import Path
from typing import Any


def field_docs(cls) -> dict[str, str]:
    """Docstrings of a dataclass's fields (string literals following each field)."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def parse_settings(cls, argv: list[str] | None = None):
    """Build the settings dataclass ``cls`` from the command line (``--help`` documents it)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    parser = argparse.ArgumentParser(description=(cls.__doc__ or "").strip(),
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kind = hints[f.name]
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=docs.get(f.name))
        elif kind in (int, float, str):
            parser.add_argument(flag, type=kind, default=default, help=docs.get(f.name))
        else:  # tuples: comma-separated
            elem = typing.get_args(kind)[0] if typing.get_args(kind) else str
            parser.add_argument(flag, type=lambda v, e=elem: tuple(e(x) for x in v.split(",") if x.strip()),
                                default=default, help=f"{docs.get(f.name)} (comma-separated)")
    ns = parser.parse_args(argv)
    try:
        return cls(**vars(ns))
    except ValueError as exc:
        parser.error(str(exc))


def versions() -> dict[str, str]:
    import numpy
    import scipy

    out = {"python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__,
           "platform": platform.platform(), "machine": platform.machine(), "cpus": str(os.cpu_count())}
    if hasattr(os, "getloadavg"):  # other processes on the machine skew every timing: record them
        out["load_average_1min"] = f"{os.getloadavg()[0]:.2f}"
    try:
        from importlib.metadata import version

        out["mdpsolver"] = version("mdpsolver")
    except Exception:  # noqa: BLE001 - optional
        pass
    return out


def _jsonable(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if dataclasses.is_dataclass(x):
        return dataclasses.asdict(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_json_atomic(path, data: Any) -> Path:
    """Write JSON through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=2, default=_jsonable)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_png_atomic(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp.png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def table(rows: list[list[Any]], header: list[str]) -> str:
    """A plain Markdown table."""
    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    cells = [header] + [[fmt(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in cells]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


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
