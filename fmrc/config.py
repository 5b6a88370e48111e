"""One style for every configuration file: a versioned msgspec Struct per format.

A format is a ``msgspec.Struct`` with ``forbid_unknown_fields=True`` (so a
misspelt key is refused with its name), its constraints declared on the fields
(``Annotated[int, Meta(ge=1, description=...)]``) and its defaults as field
defaults, the one place they live.  Checks across fields go in
``__post_init__`` and raise :class:`ConfigError`.  :func:`load_config` and
:func:`decode` turn every failure into one line naming the file, the key path
(``$.a.b[0]``) and what was expected; :func:`fields_table` writes the docs'
tables from the same Structs.
"""

from __future__ import annotations

import json
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import msgspec

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file (or object) that does not fit its format; the message is one line."""


def decode(data: Any, type_: type[T], source: str) -> T:
    """Decode JSON text/bytes or an already parsed object into `type_`; `source` names it in errors."""
    try:
        if isinstance(data, (str, bytes, bytearray, memoryview)):
            return msgspec.json.decode(data, type=type_)
        return msgspec.convert(data, type_)
    except msgspec.DecodeError as exc:  # ValidationError is a DecodeError
        raise ConfigError(f"{source}: {_one_line(exc)}") from None
    except ConfigError as exc:  # a __post_init__ check when the object was built directly
        raise ConfigError(f"{source}: {exc}") from None


def load_config(path: str | Path, type_: type[T]) -> T:
    """Read the file at `path` and decode it into `type_` (a missing file is an OSError)."""
    path = Path(path)
    return decode(path.read_bytes(), type_, str(path))


def load_as_dict(source: str | Path | Mapping[str, Any] | None, type_: type, what: str) -> dict[str, Any]:
    """A file, a dict or None (the defaults) checked by the Struct ``type_``, as builtins: what the
    scorers' rules are handed around as."""
    if source is None:
        return dump(type_())
    if isinstance(source, Mapping):
        return dump(decode(dict(source), type_, what))
    return dump(load_config(source, type_))


def dump(obj: Any) -> Any:
    """The JSON builtins form of a Struct (lists, not tuples): what ``decode`` reads back."""
    return msgspec.json.decode(msgspec.json.encode(obj))


def _one_line(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    if " - at `$" not in text:  # msgspec leaves out the path of the top level
        text += " - at `$`"
    return text


# -- docs --------------------------------------------------------------------------
def fields_table(type_: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, default, constraint, description) of every field of `type_`, nested Structs
    flattened as ``outer.inner`` (lists of Structs as ``outer[].inner``)."""
    rows = []
    hints = typing.get_type_hints(type_, include_extras=True)
    for f in msgspec.structs.fields(type_):
        key = prefix + f.encode_name
        hint = hints[f.name]
        inner = _struct_in(hint)
        rows.append((key, "see below" if inner and not inner[1] else _default(f), _constraint(hint),
                     _description(hint)))
        if inner is not None:
            rows += fields_table(inner[0], key + ("[]." if inner[1] else "."))
    return rows


def markdown_table(type_: type) -> str:
    lines = ["| key | default | constraint | meaning |", "|---|---|---|---|"]
    for key, default, constraint, what in fields_table(type_):
        lines.append(f"| `{key}` | {default} | {constraint} | {what} |")
    return "\n".join(lines)


def _default(f: msgspec.structs.FieldInfo) -> str:
    if f.required:
        return "required"
    value = f.default if f.default is not msgspec.NODEFAULT else f.default_factory()
    return "`" + json.dumps(dump(value)) + "`" if value is not None else "absent"


def _metas(hint: Any) -> list[msgspec.Meta]:
    out = []
    if typing.get_origin(hint) is typing.Annotated:
        out += [m for m in hint.__metadata__ if isinstance(m, msgspec.Meta)]
        hint = typing.get_args(hint)[0]
    for arg in typing.get_args(hint):
        out += _metas(arg)
    return out


_BOUNDS = (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<"), ("min_length", "length >="),
           ("max_length", "length <="), ("pattern", "matches"))


def _constraint(hint: Any) -> str:
    parts = [_type_name(hint)]
    for meta in _metas(hint):
        for attr, sign in _BOUNDS:
            v = getattr(meta, attr)
            if v is not None:
                parts.append(f"{sign} {v}")
    return ", ".join(dict.fromkeys(parts))


def _description(hint: Any) -> str:
    return next((m.description for m in _metas(hint) if m.description), "")


def _type_name(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin is typing.Annotated:
        return _type_name(typing.get_args(hint)[0])
    if origin is typing.Literal:
        return " or ".join(json.dumps(a) for a in typing.get_args(hint))
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return " or ".join(_type_name(a) for a in typing.get_args(hint))
    if origin in (list, tuple, dict):
        args = typing.get_args(hint)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return "[" + ", ".join(_type_name(a) for a in args) + "]"
        if origin is dict:
            return "object"
        return "list of " + _type_name(args[0]) if args else "list"
    if hint is type(None):
        return "null"
    if isinstance(hint, type) and issubclass(hint, msgspec.Struct):
        return "object"
    names = {int: "integer", float: "number", str: "string", bool: "boolean"}
    return names.get(hint, getattr(hint, "__name__", str(hint)))


def _struct_in(hint: Any) -> tuple[type, bool] | None:
    """The one Struct type inside `hint` (and whether it sits in a list), if any; a union of
    several Structs (a tagged union) is documented on its own."""
    if typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    if isinstance(hint, type) and issubclass(hint, msgspec.Struct):
        return hint, False
    origin = typing.get_origin(hint)
    found = [f for f in map(_struct_in, typing.get_args(hint)) if f is not None]
    if len(found) != 1:
        return None
    return found[0][0], found[0][1] or origin in (list, tuple)
