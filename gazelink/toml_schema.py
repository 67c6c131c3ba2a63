"""TOML files read into typed schemas: msgspec Structs that forbid unknown keys.

A typo (`widht`, `colour`) or a value of the wrong type is then one message that names the
file and the key — `room.toml: room.widht: unknown key (room takes width, depth, height,
table_height)` — instead of a file that is silently half read. Ranges and cross-references stay
with each format's own code, which gets the decoded Structs.

A leaf below every package (it imports only msgspec and gazelink.errors), so the wire
contract's session layout and the sender's calibration files share it.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable
from typing import Any, TypeVar

import msgspec

from gazelink.errors import UserError

T = TypeVar("T")

#: msgspec's type names as a TOML file's author knows them
_TYPE_WORDS = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
               "array": "an array", "object": "a table"}
_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_TOKEN = re.compile(r"\.(\w+)|\[(\d+)\]")
_FIELD = re.compile(r"(unknown|missing required) field `([^`]+)`")


def parse_toml(text: str, source: str, error: Callable[[str], UserError]) -> dict[str, Any]:
    """The TOML document in `text`; `error(message)` if it is not TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None


def decode(doc: dict[str, Any], schema: type[T], source: str, error: Callable[[str], UserError],
           at: str = "") -> T:
    """`doc` as a `schema` Struct (strict: no unknown keys, no type coercion but int → float).

    Raises `error(message)` with a message `SOURCE: KEY: what is wrong`, KEY in TOML's own
    terms (`site[0].display.distance`); `at` is where `doc` sits in its file (`camera.a`) when
    it is one table of a larger document.
    """
    try:
        return msgspec.convert(doc, type=schema, strict=True)
    except msgspec.ValidationError as exc:
        raise error(f"{source}: {explain(str(exc), doc, schema, at)}") from None


def explain(message: str, doc: dict[str, Any], schema: type, at: str = "") -> str:
    """msgspec's `Expected `float`, got `str` - at `$.room.width`` as `room.width: expected a number, got ...`."""
    m = _AT.match(message)
    what, path = (m.group("what"), m.group("path") or "") if m else (message, "")
    tokens: list[str | int] = [name if name else int(index) for name, index in _TOKEN.findall(path)]
    key = ".".join(k for k in (at, _key(tokens)) if k)
    field = _FIELD.search(what)
    if field:
        name = field.group(2)
        full = f"{key}.{name}" if key else name
        if field.group(1) == "missing required":
            return f"{full}: missing"
        takes = _fields_at(msgspec.inspect.type_info(schema), tokens)
        where = key or "the file"
        return f"{full}: unknown key ({where} takes {', '.join(takes)})" if takes else f"{full}: unknown key"
    words = re.sub(r"`([^`]+)`", _type_words, what)
    words = words[:1].lower() + words[1:]
    found, value = _value_at(doc, tokens)
    shown = f" ({value!r})" if found and not isinstance(value, dict | list) else ""
    return f"{key or 'the file'}: {words}{shown}"


def _type_words(m: re.Match[str]) -> str:
    """`float | null` as "a number": TOML has no null, an optional key is simply left out."""
    names = [n.strip() for n in m.group(1).split("|") if n.strip() != "null"]
    return " or ".join(_TYPE_WORDS.get(n, n) for n in names)


def _key(tokens: list[str | int]) -> str:
    out = ""
    for t in tokens:
        out += f"[{t}]" if isinstance(t, int) else (f".{t}" if out else t)
    return out


def _value_at(doc: Any, tokens: list[str | int]) -> tuple[bool, Any]:
    for t in tokens:
        try:
            doc = doc[t]
        except (KeyError, IndexError, TypeError):
            return False, None
    return True, doc


def _fields_at(info: Any, tokens: list[str | int]) -> list[str]:
    """The keys the table at `tokens` takes, following the schema (empty where it is no table)."""
    for t in tokens:
        info = _unwrap(info)
        if isinstance(t, int) and isinstance(info, msgspec.inspect.ListType | msgspec.inspect.TupleType):
            info = info.item_type if isinstance(info, msgspec.inspect.ListType) else info.item_types[t]
        elif isinstance(t, str) and isinstance(info, msgspec.inspect.StructType):
            info = next((f.type for f in info.fields if f.encode_name == t), None)
        else:
            return []
    info = _unwrap(info)
    return [f.encode_name for f in info.fields] if isinstance(info, msgspec.inspect.StructType) else []


def _unwrap(info: Any) -> Any:
    """The Struct in an optional Struct (`X | None`)."""
    if isinstance(info, msgspec.inspect.UnionType):
        structs = [t for t in info.types if isinstance(t, msgspec.inspect.StructType)]
        return structs[0] if len(structs) == 1 else info
    return info
