"""TOML tables validated into typed, frozen dataclasses.

Each part of the app pairs its own config dataclass with its implementation (as
LeRobot does); this module only knows how to check a table against one. Errors
name the file/section, the field, the value and what was expected.
"""

from __future__ import annotations

import dataclasses
import sys
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from pepper_app.core.errors import ConfigError

T = TypeVar("T")


def loads_toml(text: str) -> dict[str, Any]:
    """`tomllib.loads`, failing on bad input only with `tomllib.TOMLDecodeError`.

    tomllib lets two other errors escape on hostile text: `RecursionError` for
    arrays or inline tables nested thousands deep, and `ValueError` for an
    integer longer than Python's int-string digit limit (4300). Both become a
    `TOMLDecodeError` saying what is expected, so every caller that handles bad
    TOML handles these too.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        raise
    except RecursionError:
        raise tomllib.TOMLDecodeError(
            "arrays or inline tables nested too deep: expected a shallower document"
        ) from None
    except ValueError:  # tomllib's only other ValueError: int() past the digit limit
        raise tomllib.TOMLDecodeError(
            f"an integer of more than {sys.get_int_max_str_digits()} digits: "
            "expected a shorter number"
        ) from None


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O, encoding and syntax problems into `ConfigError`."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(path), "<file>", str(path), f"a readable TOML file ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            str(path), "<encoding>", f"byte {exc.start}", "a UTF-8 TOML file"
        ) from None
    try:
        return loads_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<syntax>", str(exc), "valid TOML") from exc


MAX_JSON5_NESTING = 64
"""Deepest `[`/`{` nesting a JSON5 file handed to zenoh may have. zenoh's parser
recurses once a level and, some tens of thousands deep, overflows the stack: the
process dies with SIGSEGV, no exception to catch. Real configs nest under 10."""


def json5_nesting(text: str) -> int:
    """How deep `[` and `{` nest in JSON/JSON5 `text`, outside strings and comments.

    An unbalanced or unterminated text still gets a number (the parser reports
    its syntax); this only bounds the depth before the text reaches the parser.
    """
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c in "\"'":
            i += 1
            while i < n and text[i] != c:
                i += 2 if text[i] == "\\" else 1
        elif text.startswith("//", i):
            end = text.find("\n", i)
            i = n if end < 0 else end
        elif text.startswith("/*", i):
            end = text.find("*/", i + 2)
            i = n if end < 0 else end + 1
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return deepest


def read_json5_text(path: Path, where: str, field: str) -> str:
    """The text of a JSON5 file for zenoh, checked so that parsing it cannot crash.

    Args:
        path: the file.
        where: the section or file a `ConfigError` names.
        field: the field a `ConfigError` names.

    Raises:
        ConfigError: the file is unreadable (missing, a directory), not UTF-8, or
            nests `[`/`{` deeper than `MAX_JSON5_NESTING`.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(where, field, str(path), f"a readable JSON5 file ({exc})") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            where,
            field,
            str(path),
            f"a UTF-8 JSON5 file (line {line}: byte {data[exc.start]:#04x} is not UTF-8)",
        ) from None
    if json5_nesting(text) > MAX_JSON5_NESTING:
        raise ConfigError(
            where,
            field,
            str(path),
            f"a JSON5 file nesting [ and {{ at most {MAX_JSON5_NESTING} deep",
        )
    return text


def one_line(message: object) -> str:
    """`message` as one line (a parser's multi-line report, for a one-line error)."""
    return " ".join(str(message).split())


def read_sections(path: Path, sections: Sequence[str]) -> dict[str, Any]:
    """Read a TOML file whose top level may only hold the tables `sections`.

    Raises:
        ConfigError: the file is unreadable or not TOML (see `read_toml`), names a
            table not in `sections`, or gives a section as a value, not a table.
    """
    data = read_toml(path)
    for key, value in data.items():
        if key not in sections:
            raise ConfigError(str(path), key, value, f"a known section ({', '.join(sections)})")
        if not isinstance(value, dict):
            raise ConfigError(str(path), key, value, f"a table [{key}]")
    return data


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in get_args(tp))
    if tp is type(None):
        return "nothing (omit the field)"
    if origin in (tuple, list):
        return f"a list of {_describe(get_args(tp)[0])}"
    if dataclasses.is_dataclass(tp):
        return f"a table [{getattr(tp, '__name__', tp)}]"
    return getattr(tp, "__name__", str(tp))


_MISFIT = object()  # what a coercion returns for a value that does not fit the type


def _coerce(tp: Any, value: Any, where: str, field: str) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        if value in get_args(tp):
            return value
    elif origin in (typing.Union, types.UnionType):
        for arg in get_args(tp):
            if arg is type(None) and value is None:
                return None
            try:
                return _coerce(arg, value, where, field)
            except ConfigError:
                continue
    elif origin in (tuple, list):
        (item,) = get_args(tp)[:1]
        if isinstance(value, list):
            items = [_coerce(item, v, where, f"{field}[{i}]") for i, v in enumerate(value)]
            return tuple(items) if origin is tuple else items
    elif dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, dict):
            return from_table(tp, value, f"{where}.{field}")
    else:
        coerced = _coerce_plain(tp, value)
        if coerced is not _MISFIT:
            return coerced
    raise ConfigError(where, field, value, _describe(tp))


def _coerce_plain(tp: Any, value: Any) -> Any:
    """`value` as a plain type (float, int, Path or any class), or `_MISFIT`."""
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is Path:
        if isinstance(value, str):
            return Path(value)
    elif isinstance(tp, type) and isinstance(value, tp):
        return value
    return _MISFIT


def from_table(cls: type[T], table: dict[str, Any], where: str) -> T:
    """Build dataclass `cls` from `table`; unknown keys and bad values raise `ConfigError`.

    A dataclass may define `validate(self) -> None` for range checks; it is called
    after construction and should raise `ConfigError` itself.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            known = ", ".join(sorted(fields)) or "none"
            raise ConfigError(where, key, table[key], f"a known field (known: {known})")
    kwargs = {name: _coerce(hints[name], table[name], where, name) for name in table}
    instance = cls(**kwargs)
    validate = getattr(instance, "validate", None)
    if callable(validate):
        validate()
    return instance


def check_range(
    where: str, field: str, value: float, lo: float | None = None, hi: float | None = None
) -> None:
    """Raise `ConfigError` unless lo <= value <= hi (either bound optional; NaN never is)."""
    if value != value or (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        raise ConfigError(where, field, value, f"a number in [{lo_s}, {hi_s}]")
