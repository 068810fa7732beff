"""Command-line flags from config dataclasses: one flag per field, its help from the field's comment.

A field without a default is a positional argument; a ``bool`` is ``--flag`` / ``--no-flag``; a tuple takes one
or more values. A field that holds another config dataclass (``EvalPlanningConfig.run``) contributes that
config's flags under their own names, except those the outer config sets itself, listed in its ``PER_RUN``
class attribute. The help text is the comment on the field's line, or the comment lines right above it.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import io
import textwrap
import tokenize
import tomllib
import types
import typing
from functools import cache
from pathlib import Path


@cache
def field_comments(cls: type) -> dict[str, str]:
    """Field name -> its comment in the class source (the comment lines above it, then the one on its line)."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    comments: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
    lines = source.splitlines()
    out = {}
    for node in ast.parse(source).body[0].body:
        if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
            continue
        above, row = [], node.lineno - 1
        while row >= 1 and lines[row - 1].strip().startswith("#"):
            above.insert(0, comments.get(row, ""))
            row -= 1
        text = " ".join([*above, *(comments[r] for r in range(node.lineno, node.end_lineno + 1) if r in comments)])
        out[node.target.id] = text.strip()
    return out


def _nested(cls: type) -> dict[str, type]:
    """Fields of ``cls`` that hold a config dataclass: name -> that dataclass."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if dataclasses.is_dataclass(hints[f.name])}


def _per_run(cls: type) -> dict[str, tuple[str, ...]]:
    return getattr(cls, "PER_RUN", {})


def _flags(cls: type) -> list[tuple[tuple[str, ...], dataclasses.Field, type, str]]:
    """(path, field, type, help) of every flag of ``cls``, nested configs flattened."""
    hints, comments, nested = typing.get_type_hints(cls), field_comments(cls), _nested(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.name in nested:
            skip = set(_per_run(cls).get(f.name, ()))
            out += [((f.name, *path), g, t, h) for path, g, t, h in _flags(nested[f.name]) if path[0] not in skip]
        else:
            out.append(((f.name,), f, hints[f.name], comments.get(f.name, "")))
    return out


def _scalar(tp: type) -> type:
    """The argparse ``type`` for a field annotation: ``tuple[X, ...]`` -> X, ``X | None`` -> X."""
    origin = typing.get_origin(tp)
    if origin is tuple:
        return typing.get_args(tp)[0]
    if origin in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(tp) if a is not type(None))
    return tp


def _default(cls: type, path: tuple[str, ...]):
    """The default of a nested field, from the outer field's own default: building ``cls()`` would run its
    checks (that the default checkpoints exist, relative to the working directory) for every subcommand."""
    f = next(f for f in dataclasses.fields(cls) if f.name == path[0])
    obj = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    for name in path[1:]:
        obj = getattr(obj, name)
    return obj


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type) -> None:
    """One argument per (flattened) field of ``cls``; raises where two nested fields would share a flag."""
    seen: dict[str, tuple[str, ...]] = {}
    for path, f, tp, help_text in _flags(cls):
        name = path[-1]
        if name in seen:
            raise TypeError(f"{cls.__name__}: {'.'.join(path)} and {'.'.join(seen[name])} would both be --{name}")
        seen[name] = path
        dest = "__".join(path)
        help_text = help_text.replace("%", "%%")  # argparse expands %-formats in help ("5% of lr")
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            parser.add_argument(dest, metavar=name.upper(), type=_scalar(tp), help=help_text)
            continue
        default = _default(cls, path) if len(path) > 1 else (
            f.default if f.default is not dataclasses.MISSING else f.default_factory())
        flag = f"--{name.replace('_', '-')}"
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, dest=dest,
                                help=f"{help_text} (default: %(default)s)")
        elif typing.get_origin(tp) is tuple:
            shown = " ".join(map(str, default)) or "none"
            parser.add_argument(flag, type=_scalar(tp), nargs="+" if default else "*", default=default, dest=dest,
                                metavar=name.upper(), help=f"{help_text} (default: {shown})")
        else:
            parser.add_argument(flag, type=_scalar(tp), default=default, dest=dest, metavar=name.upper(),
                                help=f"{help_text} (default: %(default)s)")


def from_args(cls: type, args: argparse.Namespace, prefix: tuple[str, ...] = ()):
    """The config ``cls`` from parsed arguments; nested configs keep their defaults where no flag sets them."""
    nested = _nested(cls)
    values = {}
    for f in dataclasses.fields(cls):
        path = (*prefix, f.name)
        if f.name in nested:
            values[f.name] = from_args(nested[f.name], args, path)
            continue
        dest = "__".join(path)
        if hasattr(args, dest):
            v = getattr(args, dest)
            values[f.name] = tuple(v) if isinstance(v, list) else v
    try:
        return cls(**values)
    except ValueError as exc:  # the config names its field; a person typed the flag
        message = str(exc)
        f = next((f for f in dataclasses.fields(cls) if message.split(" ", 1)[0] == f.name and f.name not in nested),
                 None)
        if f is None:
            raise
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        raise ValueError(f"{f.name.upper() if required else '--' + f.name.replace('_', '-')}: {message}") from exc


def apply_config(parser: argparse.ArgumentParser, path: str) -> None:
    """Set ``parser``'s defaults from a TOML file of ``flag_name = value`` lines (``max_steps = 4``,
    ``follow_containers = false``, ``data = ["data/train"]``); ValueError naming the file and key at fault."""
    try:
        values = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--config {path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"--config {path}: not a readable TOML file ({exc})") from None
    dests = {a.option_strings[0][2:].replace("-", "_"): a for a in parser._actions
             if a.option_strings and a.option_strings[0].startswith("--") and a.dest not in ("help", "config")}
    defaults = {}
    for key, value in values.items():
        if key not in dests:
            raise ValueError(f"--config {path}: {key!r} is not a flag of this command; use some of {sorted(dests)}")
        action = dests[key]
        is_flag = isinstance(action, argparse.BooleanOptionalAction)
        many = action.nargs in ("+", "*")
        if is_flag != isinstance(value, bool) or isinstance(value, dict) or isinstance(value, list) != many:
            kind = "true or false" if is_flag else "a list" if many else "a single value"
            raise ValueError(f"--config {path}: {key} must be {kind}, got {value!r}")
        try:
            convert = action.type or (lambda v: v)
            defaults[action.dest] = [convert(v) for v in value] if many else convert(value)
        except (TypeError, ValueError):
            raise ValueError(f"--config {path}: {key} = {value!r} is not a valid value") from None
    parser.set_defaults(**defaults)
