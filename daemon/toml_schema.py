"""TOML tables -> frozen dataclasses, with every problem found in one pass.

A *schema* is a tree of frozen dataclasses: one per TOML table, one field per key. A field's
type says what the key holds (bool, int, float - an integer is accepted and made a float -,
str, a StrEnum's values, ``X | None`` for a key without a default, ``tuple[X, ...]`` or a
fixed ``tuple[X, Y]`` for arrays, a dataclass for a sub-table); its metadata
(:func:`checks`) adds value checks of the whole value and of each array element. Strings are
never cast to numbers.

:func:`build` reads tables over a fallback instance and records each problem (a
:class:`ConfigProblem`: file, dotted key, expected, found, and a "did you mean" for unknown
keys and enum values) in a :class:`Problems` instead of stopping at the first; it still
returns a whole object so that checks across keys can run too. :func:`tables_of` is the
inverse, for writing TOML.
"""

from __future__ import annotations

import difflib
import enum
import math
import os
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from typing import Any, Union, get_args, get_origin, get_type_hints

from markovgps.core.errors import ConfigError

#: A value check: returns when the value is fine, raises :class:`CheckError` otherwise.
Check = Callable[[Any], None]
#: Picks the fallback of a table from what the table gives: (schema class, table, fallback).
Preset = Callable[[Any, Mapping[str, object], Any], Any]


@dataclass(frozen=True, slots=True)
class ConfigProblem:
    """One invalid key: where (``file``, dotted ``key``), what was ``expected``, what was
    ``found``; ``hint`` is a close valid name ("did you mean") or empty."""

    file: str
    key: str
    expected: str
    found: str
    hint: str = ""

    def __str__(self) -> str:
        where = f"{self.file}: {self.key}" if self.key else self.file
        text = f"{where}: expected {self.expected}, found {self.found}"
        return f"{text} (did you mean {self.hint!r}?)" if self.hint else text


class ConfigInvalidError(ConfigError):
    """A configuration with one or more problems; ``problems`` lists all of them."""

    def __init__(self, problems: Sequence[ConfigProblem]) -> None:
        self.problems = tuple(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


class CheckError(ConfigError):
    """Raised by a value check: ``expected`` text and, optionally, a better ``found`` text.

    :func:`build` catches it and records a problem; it does not leave the walker.
    """

    def __init__(self, expected: str, found: str | None = None) -> None:
        super().__init__(expected)
        self.expected = expected
        self.found = found


class Problems:
    """Collects the problems of one source (a file, the command line)."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.items: list[ConfigProblem] = []

    def add(self, key: str, expected: str, found: str, hint: str = "") -> None:
        self.items.append(ConfigProblem(self.file, key, expected, found, hint))

    def has(self, key: str) -> bool:
        """True when a problem was recorded for ``key`` already."""
        return any(p.key == key for p in self.items)

    def raise_if_any(self) -> None:
        if self.items:
            raise ConfigInvalidError(self.items)


def describe(value: object) -> str:
    """A value as TOML would spell it, with its TOML type: ``"fast" (string)``."""
    if isinstance(value, dict):
        keys = ", ".join(str(k) for k in value)
        return f"a table ({keys})" if keys else "an empty table"
    kind = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array"}
    return f"{literal(value)} ({kind.get(type(value), type(value).__name__)})"


def literal(value: object) -> str:
    """``value`` spelt as in TOML (strings in double quotes, true/false)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{...}"
    return str(value)


def closest(name: str, choices: Sequence[str]) -> str:
    """The choice closest to a misspelt ``name`` (difflib), or "" when none is close."""
    match = difflib.get_close_matches(name, choices, n=1, cutoff=0.6)
    return match[0] if match else ""


def range_check(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    why: str = "",
) -> Check:
    """A check that a number lies in the interval; its text reads ``a value > 0`` etc.,
    followed by `` (why)`` when ``why`` says why the bound is there."""
    if low is not None and high is not None:
        text = f"a value in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        text = f"a value {'>' if low_open else '>='} {low:g}"
    else:
        text = f"a value {'<' if high_open else '<='} {high:g}"
    if why:
        text += f" ({why})"

    def check(value: float) -> None:
        if low is not None and (value <= low if low_open else value < low):
            raise CheckError(text)
        if high is not None and (value >= high if high_open else value > high):
            raise CheckError(text)

    return check


def all_of(*each: Check) -> Check:
    """A check that passes when every check in ``each`` does; the first failure is reported."""

    def check(value: Any) -> None:
        for one in each:
            one(value)

    return check


def absolute_path(value: str) -> None:
    """Check: an absolute path."""
    if not value or not os.path.isabs(value):
        raise CheckError("an absolute path")


def checks(check: Check | None = None, each: Check | None = None) -> dict[str, Check | None]:
    """Field metadata (``field(metadata=checks(...))``): checks of the value and its elements."""
    return {"check": check, "each": each}


def key_fields(cls: Any) -> list[Any]:
    """The fields of a schema dataclass that are TOML keys (``metadata={"not_a_key": True}``
    marks one that is not)."""
    return [f for f in fields(cls) if not f.metadata.get("not_a_key")]


_BAD = object()


def convert(tp: Any, value: object, key: str, out: Problems) -> object:
    """``value`` as the schema type ``tp``, or a private marker after recording a problem."""
    if get_origin(tp) in (Union, types.UnionType):
        (tp,) = [a for a in get_args(tp) if a is not type(None)]
    if tp is bool:
        if isinstance(value, bool):
            return value
        out.add(key, "a boolean (true or false)", describe(value))
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        out.add(key, "an integer", describe(value))
    elif tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if math.isfinite(value):
                return float(value)
            out.add(key, "a finite number", describe(value))
        else:
            out.add(key, "a number", describe(value))
    elif tp is str:
        if isinstance(value, str):
            return value
        out.add(key, "a string", describe(value))
    elif isinstance(tp, type) and issubclass(tp, enum.StrEnum):
        names = [m.value for m in tp]
        if isinstance(value, str) and value in names:
            return tp(value)
        hint = closest(value, names) if isinstance(value, str) else ""
        out.add(key, "one of " + ", ".join(f'"{n}"' for n in names), describe(value), hint)
    elif get_origin(tp) is tuple:
        return _convert_array(get_args(tp), value, key, out)
    else:  # pragma: no cover - a schema field of a type this walker does not know
        raise TypeError(f"{key}: unsupported schema type {tp!r}")
    return _BAD


def _convert_array(args: tuple[Any, ...], value: object, key: str, out: Problems) -> object:
    homogeneous = len(args) == 2 and args[1] is Ellipsis
    if not isinstance(value, list) or (not homogeneous and len(value) != len(args)):
        count = "" if homogeneous else f" of {len(args)} "
        what = {str: "strings", float: "numbers", int: "integers"}.get(args[0], "values")
        out.add(key, f"an array{count or ' of '}{what}", describe(value))
        return _BAD
    # elements of a wrong type stay in as _BAD, so that the others are still checked
    return tuple(
        convert(args[0] if homogeneous else args[i], item, f"{key}[{i}]", out)
        for i, item in enumerate(value)
    )


def _run_checks(
    meta: Mapping[str, Any], value: object, raw: object, key: str, out: Problems
) -> tuple[bool, object]:
    """Apply the field's ``each`` and ``check`` to ``value`` (``raw`` as written): (valid,
    usable value).

    For an array with bad elements the usable value holds the good ones (for the checks
    across keys, which then still see them; the configuration is rejected anyway).
    """
    each: Check | None = meta.get("each")
    if isinstance(value, tuple):
        good = []
        for i, item in enumerate(value):
            if item is _BAD:
                continue
            try:
                if each is not None:
                    each(item)
                good.append(item)
            except CheckError as bad:
                out.add(f"{key}[{i}]", bad.expected, bad.found or describe(item))
        if len(good) != len(value):
            return False, tuple(good)
    check: Check | None = meta.get("check")
    if check is not None:
        try:
            check(value)
        except CheckError as bad:
            out.add(key, bad.expected, bad.found or describe(raw))
            return False, value
    return True, value


def build(
    cls: Any,
    given: Mapping[str, object],
    fallback: Any,
    out: Problems,
    path: str = "",
    preset: Preset | None = None,
) -> Any:
    """An instance of the dataclass ``cls`` from the TOML table ``given`` over ``fallback``.

    Keys absent from ``given`` (and invalid ones, after their problem is recorded) keep the
    fallback's value, so one pass finds every problem and still returns a whole object.
    ``preset`` may replace a table's fallback according to what the table gives.
    """
    hints = get_type_hints(cls)
    names = [f.name for f in key_fields(cls)]
    for key in given:
        if key not in names:
            table = f"[{path}]" if path else "the top level"
            listing = ", ".join(names)
            found = f"unknown key {key!r}" if path else f"unknown table or key {key!r}"
            out.add(_dotted(path, key), f"a key of {table} ({listing})", found, closest(key, names))
    if preset is not None:
        fallback = preset(cls, given, fallback)
    values: dict[str, Any] = {}
    for f in key_fields(cls):
        default = getattr(fallback, f.name)
        values[f.name] = default
        if f.name not in given:
            continue
        key, value, tp = _dotted(path, f.name), given[f.name], hints[f.name]
        if is_dataclass(tp):
            if isinstance(value, dict):
                values[f.name] = build(tp, value, default, out, key, preset)
            else:
                out.add(key, f"a table [{key}]", describe(value))
            continue
        converted = convert(tp, value, key, out)
        if converted is _BAD:
            continue
        valid, usable = _run_checks(f.metadata, converted, value, key, out)
        if valid or get_args(tp)[-1:] == (Ellipsis,):  # a list keeps its good elements
            values[f.name] = usable
    return cls(**values)


def _dotted(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def tables_of(obj: Any) -> dict[str, Any]:
    """A schema instance as TOML tables; keys whose value is None are left out."""
    tables: dict[str, Any] = {}
    for f in key_fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        if is_dataclass(value):
            tables[f.name] = tables_of(value)
        elif isinstance(value, enum.StrEnum):
            tables[f.name] = value.value
        elif isinstance(value, tuple):
            tables[f.name] = list(value)
        else:
            tables[f.name] = value
    return tables
