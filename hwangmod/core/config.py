"""TOML specs validated up front: unknown keys, wrong types and impossible ranges are one clear line.

A schema maps each section to its keys: ``key: Field(kind, default, check)``. ``kind`` is one of
int, float, str, bool, "range" (a [lo, hi] pair, or a single number meaning [x, x]), "choice" (a str
from ``choices``), "list" (of str) or "floats" (a list of numbers). Errors name the file and the dotted key.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hwangmod.core.errors import SpecError


@dataclass(frozen=True)
class Field:
    kind: Any
    default: Any = None
    check: Callable[[Any], str | None] | None = None  # returns an error text or None
    choices: tuple = ()
    required: bool = False


def positive(x):
    return None if (x > 0 if not isinstance(x, list) else all(v > 0 for v in x)) else "must be > 0"


def non_negative(x):
    return None if (x >= 0 if not isinstance(x, list) else all(v >= 0 for v in x)) else "must be >= 0"


def unit_interval(x):
    return None if (0 <= x <= 1 if not isinstance(x, list) else all(0 <= v <= 1 for v in x)) else "must be within 0..1"


def load_toml(path) -> dict:
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError("file not found", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"not valid TOML ({exc})", path) from None
    except OSError as exc:
        raise SpecError(f"cannot read ({exc.strerror})", path) from None


def _coerce(value, fld: Field, path, key):
    k = fld.kind
    if k is bool:
        if not isinstance(value, bool):
            raise SpecError(f"expected true or false, got {value!r}", path, key)
        return value
    if k is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(f"expected an integer, got {value!r}", path, key)
        return value
    if k is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"expected a number, got {value!r}", path, key)
        return float(value)
    if k is str:
        if not isinstance(value, str):
            raise SpecError(f"expected a string, got {value!r}", path, key)
        return value
    if k == "choice":
        if value not in fld.choices:
            raise SpecError(f"must be one of {', '.join(map(str, fld.choices))}, got {value!r}", path, key)
        return value
    if k == "list":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SpecError(f"expected a list of strings, got {value!r}", path, key)
        return value
    if k == "floats":
        if (not isinstance(value, list) or not value
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise SpecError(f"expected a list of numbers, got {value!r}", path, key)
        return [float(v) for v in value]
    if k == "range":
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value, value]
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise SpecError(f"expected a number or a [min, max] pair, got {value!r}", path, key)
        if value[0] > value[1]:
            raise SpecError(f"min {value[0]} is greater than max {value[1]}", path, key)
        return [float(v) for v in value]
    raise AssertionError(k)


def validate(doc: dict, schema: dict[str, dict[str, Field]], path) -> dict:
    """Return {section: {key: value}} with defaults filled; raise SpecError on the first problem."""
    out = {}
    for section in doc:
        if section not in schema:
            raise SpecError(f"unknown section [{section}] (known: {', '.join(schema)})", path)
        if not isinstance(doc[section], dict):
            raise SpecError("expected a table", path, section)
    for section, fields in schema.items():
        table = doc.get(section, {})
        for key in table:
            if key not in fields:
                raise SpecError(f"unknown key (known: {', '.join(fields)})", path, f"{section}.{key}")
        vals = {}
        for key, fld in fields.items():
            dotted = f"{section}.{key}"
            if key not in table:
                if fld.required:
                    raise SpecError("missing required key", path, dotted)
                vals[key] = fld.default
                continue
            v = _coerce(table[key], fld, path, dotted)
            if fld.check is not None and (msg := fld.check(v)):
                raise SpecError(f"{msg}, got {table[key]!r}", path, dotted)
            vals[key] = v
        out[section] = vals
    return out
