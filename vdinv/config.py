"""Frozen dataclasses from TOML tables: unknown keys are rejected with their full name."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import typing
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

from vdinv.errors import InputError

T = TypeVar("T")


def _tupled(value: Any) -> Any:
    """TOML arrays become tuples (hashable, immutable), recursively."""
    if isinstance(value, list):
        return tuple(_tupled(v) for v in value)
    return value


def from_mapping(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields come from sub-tables.

    ``where`` is the dotted prefix used in error messages (``"optimizer."``).
    """
    if not isinstance(data, Mapping):
        raise InputError(where.rstrip(".") or "file", "expected a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise InputError(where + unknown[0], f"unknown key; valid keys: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, value in data.items():
        kind = hints[name]
        args = typing.get_args(kind)
        if dataclasses.is_dataclass(kind):
            kwargs[name] = from_mapping(kind, value, f"{where}{name}.")
        elif typing.get_origin(kind) is tuple and args and dataclasses.is_dataclass(args[0]):
            if not isinstance(value, list):
                raise InputError(where + name, "expected an array of tables")
            kwargs[name] = tuple(from_mapping(args[0], v, f"{where}{name}[{i}].") for i, v in enumerate(value))
        else:
            kwargs[name] = _tupled(value)
    try:
        return cls(**kwargs)
    except InputError as err:
        name = err.field if err.field.startswith(where) else where + err.field  # specs may name their table
        raise InputError(name, str(err).split(": ", 1)[1]) from None
    except TypeError as err:
        raise InputError(where.rstrip(".") or cls.__name__, str(err)) from None


def load_toml(cls: type[T], path: str | Path) -> T:
    """Read a TOML file into dataclass ``cls``."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "file not found")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), f"not valid TOML: {err}") from None
    return from_mapping(cls, data)


def to_mapping(obj: Any) -> Any:
    """A dataclass as nested dicts and lists (JSON- and TOML-ready)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (tuple, list)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj


@lru_cache(maxsize=1)
def source_digest() -> str:
    """A hash of vdinv's own source files: cached results are reused only by the code that made them."""
    package = Path(__file__).parent
    h = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        h.update(path.relative_to(package).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def digest(*parts: Any) -> str:
    """A short hash of JSON-able parts (dataclasses allowed): the identity of a run or a cell."""
    text = json.dumps([to_mapping(p) for p in parts], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
