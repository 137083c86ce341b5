"""Typed TOML configuration shared by the companion, the simulator and the mission tools.

Every configuration is layers of tables: the package's documented defaults, perhaps a preset,
then the user's file and overrides. One merge rule lays them together: tables merge key by key,
recursively; anything else (a number, a string, a list) replaces what was there. msgspec then
turns the merged table into frozen Structs that refuse unknown keys, so a typo is an error, not
a silent default. A bad value is a ConfigError that names the layer it came from, the key path,
what was expected and what was seen (and, for an unknown key, the keys known there).
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
import re
import tomllib
import types
import typing
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, TypeVar

import msgspec
import tomli_w

T = TypeVar("T")
Layer = tuple[str, dict[str, Any]]  # (where it came from, for messages; the table)
Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]  # probabilities, rates, weights
Count = Annotated[int, msgspec.Meta(ge=0)]


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message says where, what was expected and
    what was seen."""


class Section(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One table of a configuration: typed, immutable, unknown keys refused."""

    def replace(self: T, **changes: Any) -> T:
        """A copy with some fields changed (not validated again)."""
        return msgspec.structs.replace(self, **changes)


def check(ok: bool, field: str, expected: str, got: Any) -> None:
    """A rule across fields, for a Section's __post_init__: the error names `field` (a key
    of this table, '' for the table itself), what was expected and what was seen."""
    if not ok:
        raise ValueError(f"{field + ': ' if field else ''}expected {expected}, got {got!r}")


def increasing(field: str, values: Sequence[float]) -> None:
    """`values` strictly increasing (zone edges, speed levels, curve abscissae)."""
    ordered = all(a < b for a, b in itertools.pairwise(values))
    check(ordered, field, "strictly increasing values", list(values))


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` laid on `base`: tables merge key by key, anything else replaces (neither input
    is changed)."""
    out = dict(base)
    for key, value in over.items():
        old = out.get(key)
        out[key] = merge(old, value) if isinstance(value, dict) and isinstance(old, dict) else value
    return out


@functools.cache
def _packaged(package: str, name: str) -> dict[str, Any]:
    return tomllib.loads(resources.files(package).joinpath(name).read_text(encoding="utf-8"))


def packaged(package: str, name: str) -> dict[str, Any]:
    """A TOML file shipped in `package` (its defaults), parsed once; a fresh copy each call."""
    return copy.deepcopy(_packaged(package, name))


def read(path: str | Path, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """A user's TOML file; a missing or malformed file is an `error` naming it."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{p}: file not found") from None
    except OSError as exc:
        raise error(f"{p}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML ({exc})") from None


def dumps(table: dict[str, Any]) -> str:
    """A table as TOML text (the run record's config.toml)."""
    return tomli_w.dumps(table)


def to_table(section: Any) -> dict[str, Any]:
    """A Section as a plain nested table (lists for tuples), e.g. to lay overrides on it."""
    return _plain_table(msgspec.to_builtins(section))


def _plain_table(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain_table(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain_table(v) for v in value]
    return value


def build(
    schema: type[T],
    layers: Sequence[Layer],
    error: type[ConfigError] = ConfigError,
    root: str = "",
) -> T:
    """Merge `layers` in order and convert the result to `schema`. `root` is where the table
    sits in a larger file (e.g. "humaq"), prefixed to key paths in messages."""
    table: dict[str, Any] = {}
    for _, layer in layers:
        table = merge(table, layer)
    bad = _non_finite(table, [])
    if bad is not None:
        raise error(_message(layers, root, bad, f"expected a finite number, got {_at(table, bad)}"))
    try:
        return msgspec.convert(table, schema)
    except msgspec.ValidationError as exc:
        parts, what = _explain(str(exc), schema, table)
        raise error(_message(layers, root, parts, what)) from None


def load(
    schema: type[T],
    defaults: tuple[str, str],
    path: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    error: type[ConfigError] = ConfigError,
) -> T:
    """The usual layers: a package's defaults file `defaults` = (package, name), the user's
    file at `path`, then `overrides` (a nested table, e.g. from the command line)."""
    layers = [("/".join(defaults), packaged(*defaults))]
    if path is not None:
        layers.append((str(path), read(path, error)))
    if overrides:
        layers.append(("overrides", overrides))
    return build(schema, layers, error)


def schema_of(defaults: dict[str, Any], open_tables: Sequence[str] = (), name: str = "") -> Any:
    """A Section type read off a defaults table: the keys it has, each of its value's type
    (an int default accepts only integers, a float one any number); tables whose key is in
    `open_tables` take any keys (a later loader checks them). For settings used as plain
    tables, so that a new key is one line in the defaults file."""
    fields = []
    for key, value in defaults.items():
        if isinstance(value, dict):
            kind: Any = dict[str, Any] if key in open_tables else schema_of(value, open_tables, key)
        elif isinstance(value, list):
            kinds = {type(v) for v in value}
            kind = list[kinds.pop()] if len(kinds) == 1 else list
        else:
            kind = type(value)
        fields.append((key, kind))
    return msgspec.defstruct(name or "Settings", fields, bases=(Section,))


def _non_finite(value: Any, parts: list[Any]) -> list[Any] | None:
    """The path of the first NaN or infinity in a table (TOML allows them; no setting does)."""
    items = value.items() if isinstance(value, dict) else enumerate(value)
    for key, v in items:
        if isinstance(v, float) and not math.isfinite(v):
            return [*parts, key]
        if isinstance(v, dict | list):
            found = _non_finite(v, [*parts, key])
            if found is not None:
                return found
    return None


_NAMES = {"int": "an integer", "float": "a number", "str": "a string", "bool": "true or false"}
_NAMES |= {"object": "a table", "array": "a list", "null": "nothing"}
_MISSING = object()


def _explain(text: str, schema: Any, table: Any) -> tuple[list[Any], str]:
    """(key path, "expected ..., got ...") from msgspec's message 'WHAT - at `$.a[0].b`'."""
    what, _, where = text.partition(" - at `$")
    parts = _keys(schema, _parse_path(where.rstrip("`")), table)
    seen = _at(table, parts)
    if m := re.fullmatch(r"Object contains unknown field `(.+)`", what):
        known = ", ".join(f.name for f in msgspec.structs.fields(_struct_at(schema, parts, table)))
        return [*parts, m[1]], f"unknown key (known: {known})"
    if m := re.fullmatch(r"Object missing required field `(.+)`", what):
        parts = [*parts, m[1]]
        return parts, f"missing (expected {_describe(schema, parts, table)})"
    if m := re.fullmatch(r"Expected `([^`]+)`(?:, got `\w+`)?(.*)", what):
        kinds = " or ".join(_NAMES.get(k, k) for k in m[1].split(" | "))
        return parts, f"expected {kinds}{m[2]}, got {seen!r}"
    if what.startswith(("Invalid enum value", "Invalid value")):  # a choice or a union's tag
        choices = _choices(schema, parts, table)
        return parts, f"expected one of {', '.join(map(repr, choices))}, got {seen!r}"
    if m := re.fullmatch(r"([\w\[\]\.]+): (expected .*)", what, re.DOTALL):  # check(field, ...)
        return parts + _parse_path("." + m[1]), m[2]
    return parts, what


def _parse_path(text: str) -> list[Any]:
    """'.a[0].b' -> ["a", 0, "b"]; msgspec writes a table's key as '[...]' (Ellipsis)."""
    found = re.findall(r"\.([^.\[]+)|\[(\d+|\.\.\.)\]", text)
    return [k or (... if i == "..." else int(i)) for k, i in found]


def _keys(schema: Any, parts: list[Any], table: Any) -> list[Any]:
    """Fill in the keys msgspec leaves out: the first entry of the table that does not fit."""
    while ... in parts:
        i = parts.index(...)
        kind = _walk(schema, [*parts[:i], None], table)
        wrong = (k for k, v in _at(table, parts[:i]).items() if not _fits(v, kind))
        parts[i] = next(wrong, "[...]")
    return parts


def _fits(value: Any, kind: Any) -> bool:
    try:
        msgspec.convert(value, kind)
    except msgspec.ValidationError:
        return False
    return True


def _at(table: Any, parts: Sequence[Any]) -> Any:
    for p in parts:
        try:
            table = table[p]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return table


def _walk(schema: Any, parts: Sequence[Any], table: Any) -> Any:
    """The type that describes the value at `parts` (tagged unions picked by the value's tag)."""
    tp = schema
    for i, p in enumerate(parts):
        tp = _member(_plain(tp), _at(table, parts[:i]))
        if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
            tp = {f.name: f.type for f in msgspec.structs.fields(tp)}.get(p, Any)
        elif _union(tp):  # a tagged union whose tag is missing or wrong
            tp = Any
        else:  # list[X], tuple[X, ...], dict[str, X]: X
            args = [a for a in typing.get_args(tp) if a is not Ellipsis]
            tp = args[-1] if args else Any
    return _plain(tp)


def _plain(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _union(tp: Any) -> tuple[Any, ...]:
    return typing.get_args(tp) if isinstance(tp, types.UnionType) else ()


def _member(tp: Any, value: Any) -> Any:
    """The Struct of a union (`X | None`, tagged `A | B`) that a table `value` is meant as."""
    for member in _union(tp):
        config = getattr(member, "__struct_config__", None)
        table = config is not None and isinstance(value, dict)
        if table and (config.tag_field is None or value.get(config.tag_field) == config.tag):
            return member
    return tp


def _struct_at(schema: Any, parts: Sequence[Any], table: Any) -> Any:
    return _member(_walk(schema, parts, table), _at(table, parts))


def _describe(schema: Any, parts: Sequence[Any], table: Any) -> str:
    """What belongs at `parts`, in words: 'a table', 'a number', "one of 'a', 'b'"."""
    tp = _walk(schema, parts, table)
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return "a table"
    choices = _choices(schema, parts, table)
    if choices:
        return "one of " + ", ".join(map(repr, choices))
    name = getattr(typing.get_origin(tp) or tp, "__name__", "")
    return _NAMES.get({"dict": "object", "list": "array", "tuple": "array"}.get(name, name), name)


def _choices(schema: Any, parts: Sequence[Any], table: Any) -> list[Any]:
    tp = _walk(schema, parts, table)
    if typing.get_origin(tp) is typing.Literal:
        return list(typing.get_args(tp))
    union = _union(_walk(schema, parts[:-1], table))  # a tag: the union's members name it
    return [m.__struct_config__.tag for m in union if hasattr(m, "__struct_config__")]


def _message(layers: Sequence[Layer], root: str, parts: Sequence[Any], what: str) -> str:
    """'SOURCE: key.path: what', SOURCE being the layer that set the deepest part of the path
    (the defaults only if nothing else did: they are tested)."""
    source, depth = layers[-1][0], 0
    for name, layer in layers[1:]:
        d = next((i for i in range(len(parts), 0, -1) if _at(layer, parts[:i]) is not _MISSING), 0)
        if d and d >= depth:
            source, depth = name, d
    path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in parts)
    path = (root + path) if root else path.lstrip(".")
    return ": ".join(s for s in (source, path, what) if s)
