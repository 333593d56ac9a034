"""TOML configuration files as nested frozen dataclasses: one loader, the schema from the fields.

A dataclass is a table; each field is a key (float, int, str, bool, a tuple of numbers, a free
table as `dict`) or a sub-table (a nested dataclass, or a tuple of them for an array of tables
`[[name]]`). A field with a default may be left out; `X | None = None` is an optional table. A
field's range check sits in its metadata (`field(metadata=check(positive))`). Unknown and missing
keys are errors naming file, table and key, so a typo never silently falls back to a default. One
file may hold the tables of several readers (a rig file: the controller's and the plant's): each
reads its own, and every reader refuses a top-level name that is neither its own nor declared by a
reader in the file's entry-point group (`shared`): the names are read from the installed package's
metadata, so no reader imports another.

Nothing here knows the controller or the plant.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import pathlib
import tomllib
import types
import typing


class ConfigFileError(ValueError):
    """A configuration file is unreadable, or a key is missing, unknown or out of range; the message
    names the file, the table and the key."""


RigFileError = ConfigFileError  # the name the rig-file loaders used before


def check(rule) -> dict:
    """Field metadata for a range check: rule(value) -> None or what is wrong."""
    return {"check": rule}


def positive(v):
    return None if v > 0 else "must be > 0"


def nonneg(v):
    return None if v >= 0 else "must be >= 0"


def fraction(v):
    return None if 0 < v <= 1 else "must be in (0, 1]"


def within(lo, hi, what: str = ""):
    """A range check (ints or floats) lo <= v <= hi, saying what holds the value (an object's data type)."""
    def show(x):
        return str(int(x)) if float(x).is_integer() else f"{x:g}"

    def rule(v):
        return None if lo <= v <= hi else f"must be {show(lo)}..{show(hi)}{what}"
    return rule


def one_of(*choices):
    def rule(v):
        return None if v in choices else f"must be {', '.join(map(str, choices[:-1]))} or {choices[-1]}"
    rule.choices = choices   # what a reader (a test, a listing) may enumerate
    return rule


def length(n: int):
    def rule(v):
        return None if len(v) == n else f"needs {n} values"
    return rule


def load_toml(path, _seen=()) -> dict:
    """A TOML file's document. A top-level `extends = "other.toml"` (relative to this file) starts
    from that file's document: this file's tables change its keys, table by table; a key or an
    array of tables ([[name]]) given here replaces the other file's whole."""
    path = pathlib.Path(path)
    try:
        with path.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigFileError(f"{path}: is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigFileError(f"{path}: not UTF-8 text (a TOML file is UTF-8): byte {exc.object[exc.start]:#04x} "
                              f"at offset {exc.start}") from None
    base = doc.pop("extends", None)
    if base is None:
        return doc
    if not isinstance(base, str):
        raise ConfigFileError(f"{path}: extends: expected a file name, got {base!r}")
    target = (path.parent / base).resolve()
    if target in _seen or target == path.resolve():
        raise ConfigFileError(f"{path}: extends: {base} extends this file again (a loop)")
    try:
        parent = load_toml(target, (*_seen, path.resolve()))
    except ConfigFileError as exc:
        raise ConfigFileError(f"{path}: extends: {exc}") from None
    return _merge(parent, doc)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def load(cls, path):
    """An instance of the dataclass cls from the TOML file at path."""
    return from_doc(cls, load_toml(path), str(path))


def from_doc(cls, doc: dict, source: str, shared: str | None = None):
    """An instance of the dataclass cls from a parsed TOML document (its top-level tables). With
    shared (an entry-point group), the document is one several readers share: a top-level name
    that is neither cls's nor declared in that group is an error (`check_top`)."""
    if shared is not None:
        check_top(cls, doc, source, shared)
    return table(cls, doc, source, "", top=True)


def declared(group: str) -> dict:
    """{top-level name: its reader ("module:Class")} of a shared file's entry-point group: each
    reader declares its tables by name in pyproject.toml; only the metadata is read, nothing is
    imported."""
    from importlib.metadata import entry_points
    return {ep.name: ep.value for ep in entry_points(group=group)}


def _what(name: str, v) -> str:
    if isinstance(v, dict):
        return f"table [{name}]"
    if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
        return f"array of tables [[{name}]]"
    return f"key {name!r}"


def unknown(source: str, name: str, v, known, where: str = "") -> ConfigFileError:
    """The error for a name no reader knows: one line naming the file, the table and the name,
    with the nearest known name when one is close."""
    near = difflib.get_close_matches(name, sorted(known), 1, 0.7)
    hint = f" (did you mean {near[0]!r}?)" if near else f" (known: {', '.join(sorted(known))})"
    return ConfigFileError(f"{source}: {where}unknown {_what(name, v)}{hint}")


def origin(path, name: str) -> pathlib.Path:
    """The file of an `extends` chain (path first) whose own top level holds name: where a reader
    of the merged document finds it written."""
    path = pathlib.Path(path)
    for _ in range(64):   # a chain longer than this is a loop, which load_toml refuses
        try:
            with path.open("rb") as fh:
                doc = tomllib.load(fh)
        except (OSError, ValueError):
            break
        if name in doc or not isinstance(doc.get("extends"), str):
            break
        path = (path.parent / doc["extends"]).resolve()
    return path


def check_top(cls, doc: dict, source: str, group: str) -> None:
    """ConfigFileError for a top-level name of doc that neither cls nor any reader of group
    declares: a misspelt [supervisr] is refused, never read as "no supervisor". The error names
    the file that holds it (a file this one extends, maybe)."""
    others = declared(group)
    known = {f.name for f in dataclasses.fields(cls)} | set(others)
    for name in sorted(doc):
        if name not in known:
            where = origin(source, name)
            exc = unknown(source, name, doc[name], known) if where == pathlib.Path(source) else \
                ConfigFileError(f"{unknown(str(where), name, doc[name], known)}; {source} extends it")
            if not others:   # the package's metadata is missing: say how to get it
                exc = ConfigFileError(f"{exc} [no reader declares the {group} entry points: install the "
                                      f"package (make venv)]")
            raise exc


def _kind(hint):
    """(base type, optional) of a field's type hint."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0], True
    return hint, False


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _value(hint, v, where: str, source: str, name: str):
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(v, dict):
            raise ConfigFileError(f"{source}: [{name}] must be a table, got {v!r}")
        return table(hint, v, source, name)
    if origin is tuple:
        item = typing.get_args(hint)[0]
        if dataclasses.is_dataclass(item):
            if not isinstance(v, list) or not v or not all(isinstance(x, dict) for x in v):
                raise ConfigFileError(f"{source}: [[{name}]] must be one or more tables")
            # named as a reader counts them: [segment #4] is the fourth [[segment]] table
            return tuple(table(item, x, source, f"{name} #{i + 1}") for i, x in enumerate(v))
        if item is str:
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise ConfigFileError(f"{where}: expected a list of strings, got {v!r}")
            return tuple(v)
        if not isinstance(v, list) or not all(_number(x) and (item is float or isinstance(x, int))
                                              for x in v):
            what = "integers" if item is int else "finite numbers"
            raise ConfigFileError(f"{where}: expected a list of {what}, got {v!r}")
        return tuple(item(x) for x in v)
    if hint is float:
        if not _number(v):
            raise ConfigFileError(f"{where}: expected a finite number, got {v!r}")
        return float(v)
    if hint is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigFileError(f"{where}: expected an integer, got {v!r}")
        return v
    if hint is bool:
        if not isinstance(v, bool):
            raise ConfigFileError(f"{where}: expected true or false, got {v!r}")
        return v
    if hint is str:
        if not isinstance(v, str):
            raise ConfigFileError(f"{where}: expected a string, got {v!r}")
        return v
    if hint is dict:
        if not isinstance(v, dict):
            raise ConfigFileError(f"{source}: [{name}] must be a table, got {v!r}")
        return dict(v)
    raise TypeError(f"schema: unsupported field type {hint!r}")


def table(cls, node: dict, source: str, name: str, top: bool = False):
    """An instance of cls from the table `name` (its dotted name, for messages) of a document."""
    hints = typing.get_type_hints(cls)
    values = {}
    if not top:   # a misspelt key first: named as written, not as the key it misses
        known = {f.name for f in dataclasses.fields(cls)}
        extra = sorted(k for k in node if k not in known)
        if extra:
            raise unknown(source, extra[0], node[extra[0]], known, f"[{name}] ")
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        hint, optional = _kind(hints[f.name])
        sub = f"{name}.{f.name}" if name else f.name
        is_table = dataclasses.is_dataclass(hint) or hint is dict or (
            typing.get_origin(hint) is tuple and dataclasses.is_dataclass(typing.get_args(hint)[0]))
        where = f"{source}: [{name}] {f.name}" if name else f"{source}: {f.name}"
        if f.name not in node:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            if optional:
                values[f.name] = None
                continue
            raise ConfigFileError(f"{source}: missing table [{sub}]" if is_table else f"{where}: missing")
        v = _value(hint, node[f.name], where, source, sub)
        rule = f.metadata.get("check")
        if rule is not None:
            problem = rule(v)
            if problem:
                raise ConfigFileError(f"{where}: {problem}, got {node[f.name]!r}")
        values[f.name] = v
    return cls(**values)


def replace(obj, **changes):
    """A copy of a nested config with changes given as `table_key=value` (the first '_' splits the
    table from its key: friction_coulomb_N=0.0 sets [friction] coulomb_N)."""
    tables = {}
    for flat, v in changes.items():
        table, _, key = flat.partition("_")
        tables.setdefault(table, {})[key] = v
    return dataclasses.replace(obj, **{t: dataclasses.replace(getattr(obj, t), **kv)
                                       for t, kv in tables.items()})
