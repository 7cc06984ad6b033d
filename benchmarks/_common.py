"""Shared plumbing of the benchmark scripts: settings from the command line, versions,
atomic result files.

Each benchmark declares a dataclass of settings whose fields carry a docstring (a string
literal right after the field); :func:`parse_settings` turns it into an argparse parser, so
``--help`` explains every field.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import platform
import textwrap
import typing
from pathlib import Path
from typing import Any, TypeVar

from sortenv._io import atomic_write, jsonable, write_json_atomic  # noqa: F401 - re-exported

T = TypeVar("T")


def field_docs(cls) -> dict[str, str]:
    """Docstrings of a dataclass's fields (string literals following each field)."""
    src = textwrap.dedent(inspect.getsource(cls))
    body = ast.parse(src).body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr) \
                and isinstance(getattr(nxt, "value", None), ast.Constant) and isinstance(nxt.value.value, str):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def parse_settings(cls: type[T], argv: list[str] | None = None, description: str | None = None) -> T:
    """Build ``cls`` (a dataclass of settings) from the command line."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    parser = argparse.ArgumentParser(description=description or (cls.__doc__ or "").strip(),
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        help_ = docs.get(f.name, "")
        kind = hints[f.name]
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_)
        elif kind in (int, float, str):
            parser.add_argument(flag, type=kind, default=default, help=help_)
        else:
            parser.add_argument(flag, type=str, default=default, help=help_ + " (comma-separated)")
    ns = parser.parse_args(argv)
    values = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name)
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if isinstance(default, tuple) and isinstance(v, str):
            elem = type(default[0]) if default else str
            try:
                v = tuple(elem(x) for x in v.split(",") if x.strip())
            except ValueError:
                parser.error(f"--{f.name.replace('_', '-')}={v!r}: expected comma-separated {elem.__name__} values")
        values[f.name] = v
    try:
        return cls(**values)
    except ValueError as exc:
        parser.error(str(exc))
        raise  # pragma: no cover


def versions(*modules: str) -> dict[str, str]:
    """Versions of Python, the platform and the named modules (those installed), and the load
    average (other processes on the machine skew every timing: record them)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "platform": platform.platform(),
           "machine": platform.machine(), "cpus": str(os.cpu_count())}
    if hasattr(os, "getloadavg"):
        out["load_average_1min"] = f"{os.getloadavg()[0]:.2f}"
    for name in ("numpy", "scipy", "gymnasium", "pettingzoo") + modules:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def table(rows: list[list[Any]], header: list[str]) -> str:
    """A plain Markdown table."""
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)
    cells = [header] + [[fmt(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in cells]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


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
