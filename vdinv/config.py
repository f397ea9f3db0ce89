"""Frozen dataclasses from TOML tables: unknown keys are rejected with their full name."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

from vdinv.errors import InputError

T = TypeVar("T")
INTERNAL = "internal"  # field metadata: set by the loader, not by a file (left out of the valid keys listed)


def _tupled(value: Any) -> Any:
    """TOML arrays become tuples (hashable, immutable), recursively."""
    if isinstance(value, list):
        return tuple(_tupled(v) for v in value)
    return value


def _qualified(field: str, where: str) -> str:
    """``field`` as named by a table's own checks, under the dotted prefix ``where``: a spec may
    name its fields bare (``color``) or with its table's name (``target.color``)."""
    if field.startswith(where):
        return field
    table = where.rstrip(".").rsplit(".", 1)[-1]
    if table and where.endswith(table + ".") and (field == table or field.startswith(table + ".")):
        return where[:-len(table) - 1] + field
    return where + field


def _check_type(field: str, value: Any, kind: Any) -> None:
    """Reject a TOML value whose type cannot be ``kind``: strings, booleans and arrays are checked
    here; numbers and their ranges by each spec's own checks."""
    union = typing.get_origin(kind) in (typing.Union, types.UnionType)
    if value is None and union and type(None) in typing.get_args(kind):
        return
    options = [k for k in typing.get_args(kind) if k is not type(None)] if union else [kind]
    if all(k is str for k in options) and not isinstance(value, str):
        raise InputError(field, f"expected a string, got {value!r}")
    if all(k is bool for k in options) and not isinstance(value, bool):
        raise InputError(field, f"expected true or false, got {value!r}")
    if all(typing.get_origin(k) is tuple for k in options) and not isinstance(value, list):
        raise InputError(field, f"expected an array, got {value!r}")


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
        valid = sorted(n for n, f in fields.items() if not f.metadata.get(INTERNAL))
        raise InputError(where + unknown[0], f"unknown key; valid keys: {', '.join(valid)}")
    missing = [n for n, f in fields.items() if n not in data and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise InputError(where + missing[0], "missing: this key is required")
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
            _check_type(where + name, value, kind)
            kwargs[name] = _tupled(value)
    try:
        return cls(**kwargs)
    except InputError as err:
        raise InputError(_qualified(err.field, where), err.message) from None
    except TypeError as err:
        raise InputError(where.rstrip(".") or cls.__name__, str(err)) from None


def load_toml(cls: type[T], path: str | Path) -> T:
    """Read a TOML file into dataclass ``cls``."""
    return from_mapping(cls, read_toml(path))


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file; a missing, unreadable or malformed file is an error naming it."""
    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "a folder, not a TOML file" if p.is_dir() else "file not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8-sig"))  # a byte-order mark is not TOML's, but harmless
    except UnicodeDecodeError as err:
        raise InputError(str(path), f"not a UTF-8 text file, as TOML must be ({err.reason} at byte {err.start})") \
            from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), f"not valid TOML: {err}") from None
    except OSError as err:
        raise InputError(str(path), f"cannot read the file ({err.strerror})") from None
    return data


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


def array_digest(head: bytes, arrays: Iterable[Any]) -> str:
    """A short hash of ``head`` and the values of ``arrays`` as float64 (C order; shapes are not
    hashed, so ``head`` says what fixes them): the identity of a design or of a scene's targets."""
    import numpy as np

    h = hashlib.sha256(head)
    for array in arrays:
        h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]
