"""Settings of a job from the command line, and the plumbing every job's report shares.

Each job (``ballsort SUBCOMMAND``, ``python -m benchmarks.NAME``) declares a frozen dataclass of
settings whose fields carry a docstring (a string literal right after the field);
:func:`parse_settings` turns it into an argparse parser, so ``--help`` explains every field.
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
from typing import Any, TypeVar

__all__ = ["field_docs", "parse_settings", "settings_parser", "table", "versions"]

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


def _default(f: dataclasses.Field):
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def settings_parser(cls, parser: argparse.ArgumentParser | None = None, *, prog: str | None = None,
                    description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser with one option per field of ``cls`` (help from the field's docstring;
    ``%`` in a docstring is literal)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    if parser is None:
        parser = argparse.ArgumentParser(prog=prog, description=description or (cls.__doc__ or "").strip(),
                                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        default = _default(f)
        help_ = docs.get(f.name, "").replace("%", "%%")  # argparse formats help with %
        kind = hints[f.name]
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_)
        elif kind in (int, float, str):
            parser.add_argument(flag, type=kind, default=default, help=help_)
        else:
            parser.add_argument(flag, type=str, default=default, help=help_ + " (comma-separated)")
    return parser


def settings_from(cls: type[T], ns: argparse.Namespace, parser: argparse.ArgumentParser) -> T:
    """``cls`` from parsed options (comma-separated tuples split; a ``ValueError`` of the dataclass
    becomes a usage error)."""
    values = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name)
        default = _default(f)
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


def parse_settings(cls: type[T], argv: list[str] | None = None, description: str | None = None,
                   prog: str | None = None) -> T:
    """Build ``cls`` (a dataclass of settings) from the command line."""
    parser = settings_parser(cls, prog=prog, description=description)
    return settings_from(cls, parser.parse_args(argv), parser)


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
