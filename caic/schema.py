"""TOML rig files: one reader that checks every key against a schema and names the bad one.

A schema maps a table name to {key: type}; floats accept ints; `list` values are lists of numbers.
Unknown keys and missing keys are errors, so a typo never silently falls back to a default.
"""
from __future__ import annotations

import math
import pathlib
import tomllib


class RigFileError(ValueError):
    """A rig file is unreadable or a key is missing, unknown or out of range; names file and key."""


def load_toml(path) -> dict:
    path = pathlib.Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise RigFileError(f"{path}: no such rig file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigFileError(f"{path}: not valid TOML: {exc}") from None


def table(doc: dict, name: str, schema: dict, source: str) -> dict:
    """The table `name` (dotted) of doc, checked against schema {key: (type, check or None)}."""
    node = doc
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            raise RigFileError(f"{source}: missing table [{name}]")
        node = node[part]
    out = {}
    for key, (kind, rule) in schema.items():
        where = f"{source}: [{name}] {key}"
        if key not in node:
            raise RigFileError(f"{where}: missing")
        v = node[key]
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise RigFileError(f"{where}: expected a finite number, got {v!r}")
            v = float(v)
        elif kind is int:
            if isinstance(v, bool) or not isinstance(v, int):
                raise RigFileError(f"{where}: expected an integer, got {v!r}")
        elif kind is list:
            if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and math.isfinite(x) for x in v):
                raise RigFileError(f"{where}: expected a list of finite numbers, got {v!r}")
            v = [float(x) for x in v]
        elif kind is str:
            if not isinstance(v, str):
                raise RigFileError(f"{where}: expected a string, got {v!r}")
        elif kind is bool:
            if not isinstance(v, bool):
                raise RigFileError(f"{where}: expected true or false, got {v!r}")
        if rule is not None:
            problem = rule(v)
            if problem:
                raise RigFileError(f"{where}: {problem}, got {v!r}")
        out[key] = v
    extra = sorted(k for k, v in node.items() if k not in schema and not isinstance(v, dict))
    if extra:
        raise RigFileError(f"{source}: [{name}] unknown key {extra[0]!r}")
    return out


def positive(v):
    return None if v > 0 else "must be > 0"


def nonneg(v):
    return None if v >= 0 else "must be >= 0"


def fraction(v):
    return None if 0 < v <= 1 else "must be in (0, 1]"
