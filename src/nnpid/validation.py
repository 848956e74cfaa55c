"""Checked parameters: the field types every parameter dataclass declares, and the one error style.

Every parameter class (Robot, PidTvGains, …, Config) is a pydantic v2 dataclass with STRICT
(docs/configuration.md says why pydantic): constructing one validates it, from Python
(`Config(laps=2.5)` is refused: 2.5 is not an integer) and from TOML alike (config.py). A
field's range is declared in its type (`Positive`, `Count`, …); checks that relate two fields
stay in the class's `__post_init__` and raise ValueError("key: what is wrong; expected …").
Every number is finite (allow_inf_nan=False). An optional setting's `false` is None (`OFF`),
so that a TOML file can switch it off.

:func:`describe` writes pydantic's ValidationError as one line,
``[section] key: what is wrong; expected …``.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import ConfigDict, Field, GetCoreSchemaHandler, ValidationError
from pydantic_core import CoreSchema, core_schema

STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)
_OFF_BRANCH = "function-plain["  # the tag of OFF's `false` in an error's location


class _Off:
    """`false` switches an optional setting off (TOML has no null): `Annotated[X | None, OFF]`
    also takes False, as None. A union, not a function before X's validation, so that a TOML
    array still validates as the tuple X in JSON mode."""

    def __get_pydantic_core_schema__(
        self, source: Any, handler: GetCoreSchemaHandler
    ) -> CoreSchema:
        off = core_schema.no_info_plain_validator_function(_false)
        return core_schema.union_schema([off, handler(source)], mode="left_to_right")


def _false(value: object) -> None:
    """False (not 0, which equals False) is None."""
    if value is not False:
        raise ValueError("not false")


OFF = _Off()
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(ge=0, le=1)]
Count = Annotated[int, Field(ge=1)]
NonNegativeInt = Annotated[int, Field(ge=0)]
Positive2 = tuple[Positive, Positive]
Positive3 = tuple[Positive, Positive, Positive]
NonNegative2 = tuple[NonNegative, NonNegative]
NonNegative3 = tuple[NonNegative, NonNegative, NonNegative]

_EXPECTED = {
    "float_type": "a number",
    "finite_number": "a finite number",
    "int_type": "an integer",
    "int_from_float": "an integer",
    "bool_type": "true or false",
    "string_type": "a string",
    "tuple_type": "a list",
    "dataclass_type": "a table",
    "dict_type": "a table",
}


def describe(error: ValidationError, root: Any = None, prefix: str = "",
             renamed: dict[str, str] | None = None, hidden: Sequence[str] = (),
             also: Sequence[str] = ()) -> str:  # fmt: skip
    """The first error of `error` as ``[section] key: what is wrong; expected …``.

    `root`: the class validated (its fields give an unknown key's nearest valid one and a list's
    length), `prefix` its section; `renamed`: a field -> its key in the file; `hidden`: fields
    that are not keys; `also`: more valid keys at the top level."""
    errors = error.errors(include_url=False)
    first = next(e for e in errors if not _is_off(e["loc"]))
    off = any(_is_off(e["loc"]) for e in errors)
    where = [p for p in first["loc"] if not (isinstance(p, str) and "[" in p)]  # no union tags
    renamed = renamed or {}
    loc = [*([prefix] if prefix else []),
           *(renamed.get(p, p) if isinstance(p, str) else p for p in where)]  # fmt: skip
    kind, value, ctx = first["type"], first.get("input"), first.get("ctx") or {}
    cls = _class_at(root, where[:-1]) if where else None
    return _line(kind, value, ctx, first, errors, loc, cls, root, where, renamed, hidden, also) + (
        " (or false: off)" if off else ""
    )


def one_line(error: ValueError) -> str:
    """A ValueError's message on one line: describe's for a ValidationError."""
    return describe(error) if isinstance(error, ValidationError) else str(error)


def _is_off(loc: Sequence[object]) -> bool:
    return any(isinstance(p, str) and p.startswith(_OFF_BRANCH) for p in loc)


def _line(kind: str, value: Any, ctx: dict[str, Any], first: Any, errors: list[Any],
          loc: list[Any], cls: Any, root: Any, where: list[Any], renamed: dict[str, str],
          hidden: Sequence[str], also: Sequence[str]) -> str:  # fmt: skip
    if kind in ("unexpected_keyword_argument", "extra_forbidden"):
        valid = [renamed.get(k, k) for k in _keys(cls) if k not in hidden]
        if len(where) == 1:
            valid += also
        return f"{_where(loc)}: unknown key; {_suggest(cls, str(loc[-1]), valid)}"
    if kind == "value_error":  # a __post_init__'s check, "key: what is wrong; expected …"
        message = str(ctx.get("error", first["msg"]))
        key, _, rest = message.partition(": ")
        if rest and " " not in key:
            return f"{_where([*loc, key])}: {rest}"
        return f"{_where(loc)}: {message}" if loc else message
    got = f"got {_shown(value)}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        sign = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
                "less_than_equal": "<="}[kind]  # fmt: skip
        bound = next(iter(ctx.values()))
        number = "an integer" if isinstance(bound, int) else "a number"
        return f"{_where(loc)}: {got}; expected {number} {sign} {bound:g}"
    if kind == "literal_error":
        return f"{_where(loc)}: {got}; expected {ctx['expected']}"
    if kind in ("missing", "too_long", "too_short") and loc and isinstance(loc[-1], int):
        loc = loc[:-1]
        missing = [
            e["loc"][-1]
            for e in errors
            if e["type"] == "missing" and e["loc"][:-1] == first["loc"][:-1]
        ]
        size = _length(_class_at(root, where[:-2]), str(where[-2])) or (
            max(missing) + 1 if kind == "missing" else None
        )
        return f"{_where(loc)}: got {_shown(value)}; expected {size or 'more'} entries"
    size = _length(_class_at(root, where[:-1]), str(where[-1])) if where else None
    if kind in ("too_long", "too_short") and size is not None:
        return f"{_where(loc)}: got {ctx.get('actual_length')} entries; expected {size}"
    if kind in ("too_long", "too_short"):
        size = ctx.get("min_length" if kind == "too_short" else "max_length")
        bound = "at least" if kind == "too_short" else "at most"
        return f"{_where(loc)}: got {ctx.get('actual_length')} entries; expected {bound} {size}"
    expected = _EXPECTED.get(kind, first["msg"].lower())
    return f"{_where(loc)}: {got}; expected {expected}"


def _where(loc: Sequence[object]) -> str:
    """`[section] key`, `key` at the top level, `[section] key[1]` inside a list."""
    names = [str(p) for p in loc if not isinstance(p, int)]
    index = "".join(f"[{p}]" for p in loc if isinstance(p, int))
    if not names:
        return "(top level)"
    if len(names) == 1:
        return names[0] + index
    return f"[{'.'.join(names[:-1])}] {names[-1]}{index}"


def _shown(value: object) -> str:
    """A value as a TOML file writes it (a table, true, false) or as Python does."""
    if isinstance(value, dict):
        return "a table"
    return str(value).lower() if isinstance(value, bool) else repr(value)


def _suggest(cls: Any, key: str, valid: list[str]) -> str:
    """A class's own word on a key it lacks (UNKNOWN_KEYS: RPP's Nav2 names), or the nearest
    valid key (difflib), or every valid one."""
    own: str | None = getattr(cls, "UNKNOWN_KEYS", {}).get(key)
    if own:
        return own
    near = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    if near:
        return f"did you mean {near[0]!r}?"
    return f"expected one of {', '.join(sorted(valid))}"


def _hints(cls: Any) -> dict[str, Any]:
    return typing.get_type_hints(cls) if dataclasses.is_dataclass(cls) else {}


def _keys(cls: Any) -> list[str]:
    return (
        [f.name for f in dataclasses.fields(cls) if f.init] if dataclasses.is_dataclass(cls) else []
    )


def _unwrap(hint: Any) -> Any:
    """The class inside Annotated[…] and `X | None`."""
    while typing.get_origin(hint) is Annotated:
        hint = typing.get_args(hint)[0]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return _unwrap(options[0]) if len(options) == 1 else hint
    return hint


def _class_at(root: Any, loc: Sequence[object]) -> Any:
    """The dataclass at `loc` below `root` (None if there is none)."""
    cls = root
    for part in loc:
        if not dataclasses.is_dataclass(cls):
            return None
        cls = _unwrap(_hints(cls).get(str(part)))
    return cls if dataclasses.is_dataclass(cls) else None


def _length(cls: Any, key: str) -> int | None:
    """The length of the fixed-size tuple `key` of `cls`."""
    hint = _unwrap(_hints(cls).get(key))
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and args and args[-1] is not Ellipsis:
        return len(args)
    return None
