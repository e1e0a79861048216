"""Configuration helpers: frozen dataclasses per component, TOML at the CLI boundary, unknown keys are errors.

Each component defines its own frozen dataclass (``PerceptionConfig``, ``MPCConfig``, ...) next to its code;
this module only converts between those dataclasses and TOML/dicts, strictly.
"""
from __future__ import annotations

import dataclasses
import enum
import math
import sys
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from bulletdrive.errors import BadInput

T = TypeVar("T")

MAX_TOML_BYTES = 1_000_000
"""Largest config file read [bytes]."""


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclasses recurse; unknown keys raise :class:`BadInput`
    naming the key and listing the valid ones."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls} is not a dataclass")
    if not isinstance(data, dict):
        raise BadInput(f"{where}: expected a table, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise BadInput(f"{where}: unknown key {unknown[0]!r} (valid keys: {', '.join(sorted(fields))})")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints.get(name, Any), value, f"{where}.{name}")
        if isinstance(kwargs[name], float) and not math.isfinite(kwargs[name]) and _finite_default(fields[name]):
            raise BadInput(f"{where}.{name}: expected a finite number, got {value!r}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError, OverflowError) as e:
        raise BadInput(f"{where}: {' '.join(str(e).split())}") from None


def _finite_default(f: dataclasses.Field) -> bool:
    """True when a float field's default is a finite number (then NaN/inf are refused: TOML has ``nan`` and
    ``inf`` literals); fields whose default is NaN use it as "not set"."""
    d = f.default
    return not (isinstance(d, float) and not math.isfinite(d))


def check_ranges(obj: Any, ranges: dict[str, tuple[float, float]], where: str = "") -> None:
    """``ValueError`` naming the first field of ``obj`` whose value is not a finite number in its closed
    range ``(lo, hi)`` (``math.inf`` for an open end). For configs' ``__post_init__``."""
    for name, (lo, hi) in ranges.items():
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            rng = f">= {lo:g}" if hi == math.inf else f"<= {hi:g}" if lo == -math.inf else f"in [{lo:g}, {hi:g}]"
            raise ValueError(f"{where}{name}: expected a finite number {rng}, got {v!r}")


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):  # ``X | None``: TOML has no null, so the value is an X
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return _convert(args[0], value, where)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return from_dict(tp, value, where)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            raise BadInput(f"{where}: {value!r} is not one of {[m.value for m in tp]}") from None
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadInput(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise BadInput(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise BadInput(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise BadInput(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise BadInput(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            out = tuple(_convert(args[0], v, where) for v in value)
        elif len(args) != len(value):
            raise BadInput(f"{where}: expected {len(args)} values, got {len(value)}")
        else:
            out = tuple(_convert(a, v, where) for a, v in zip(args, value))
        if any(isinstance(v, float) and not math.isfinite(v) for v in out):
            raise BadInput(f"{where}: expected finite numbers, got {list(value)!r}")
        return out
    if origin is dict and not isinstance(value, dict):
        raise BadInput(f"{where}: expected a table, got {value!r}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise BadInput(f"{where}: {value!r} is not one of {list(typing.get_args(tp))}")
        return value
    return value


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain dict (enums as values, tuples as lists) of a dataclass, suitable for JSON or TOML."""
    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, enum.Enum):
            return v.value
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v
    return conv(obj)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file is a :class:`BadInput` naming the file."""
    p = Path(path)
    if p.is_dir():
        raise BadInput(f"{p}: is a folder, expected a TOML file")
    try:
        with open(p, "rb") as f:
            raw = f.read(MAX_TOML_BYTES + 1)
    except FileNotFoundError:
        raise BadInput(f"{p}: no such file") from None
    except OSError as e:
        raise BadInput(f"{p}: cannot be read ({e.strerror or e})") from None
    if len(raw) > MAX_TOML_BYTES:
        raise BadInput(f"{p}: larger than {MAX_TOML_BYTES} bytes, not a config file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadInput(f"{p}: not valid UTF-8 (byte {e.start}), expected a TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise BadInput(f"{p}: not valid TOML ({' '.join(str(e).split())})") from None
    except RecursionError:
        raise BadInput(f"{p}: not valid TOML (nested too deeply)") from None


def dump_toml(data: dict[str, Any]) -> str:
    """Minimal TOML writer for flat or one-level-nested tables of scalars and lists (what configs hold)."""
    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")
    lines = [f"{k} = {scalar(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {scalar(vv)}" for kk, vv in v.items())
    return "\n".join(lines) + "\n"


def load_config(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load dataclass ``cls`` from a TOML file (optionally one ``[section]`` of it), strictly."""
    data = load_toml(path)
    if section is not None:
        data = data.get(section, {})
    return from_dict(cls, data, where=f"{path}:{section}" if section else str(path))
