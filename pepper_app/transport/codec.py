"""The versioned binary wire format of robot events on the bus.

Layout (little-endian), generic over the frozen dataclasses in
`pepper_app.core.events.EVENT_TYPES`:

    b"PP" | version u8 | name length u8 | type name (ASCII) | schema u32 | body

`schema` is a CRC-32 of the type's field names and types (nested ones
included), so a sender whose class differs (a field added, renamed or retyped)
is refused instead of misread. The body holds the fields in declaration order:
float f64, int i64, bool u8 (0 or 1), str u32 length + UTF-8, tuple[float, ...]
u32 count + f64 each, `X | None` u8 flag + X, a nested dataclass (`Affect`) its
own body inline. Consecutive fixed-size fields are packed by one precompiled
`struct` and each class gets straight-line generated functions, so a round trip
stays far inside the bus's overhead budget against raw zenoh, which a JSON
envelope alone broke (figures: CHANGELOG.md, benchmarks/bench_bus.py).

`decode` trusts nothing: another process, or anyone on the bus, may send
anything. Every problem raises `CodecError` naming the type, the field and what
was expected; a dataclass's own `__post_init__` checks (Affect's) run as usual.
"""

from __future__ import annotations

import dataclasses
import operator
import struct
import types
import typing
import zlib
from collections.abc import Callable
from typing import Any, get_args, get_origin, get_type_hints

from pepper_app.core.errors import PepperAppError
from pepper_app.core.events import EVENT_TYPES, RobotEvent

CODEC_VERSION: int = 1
MAGIC = b"PP"

_FIXED: dict[Any, str] = {float: "d", int: "q", bool: "B"}
_U32 = struct.Struct("<I")
_U8 = struct.Struct("<B")
_HEADER = struct.Struct("<2sBB")


class CodecError(PepperAppError):
    """A payload is not a valid event of this codec version."""


Encoder = Callable[[Any, list[bytes]], None]
Decoder = Callable[[bytes, int], tuple[Any, int]]


def _truncated(where: str, data: bytes, offset: int) -> CodecError:
    return CodecError(f"{where}: payload truncated at byte {offset} of {len(data)}")


def _fixed_run(cls: str, names: list[str], codes: str) -> tuple[Encoder, Decoder]:
    """One struct for a run of consecutive float/int/bool fields."""
    packer = struct.Struct("<" + codes)
    getter = operator.attrgetter(*names)
    single = len(names) == 1
    bools = [i for i, c in enumerate(codes) if c == "B"]
    where = f"{cls}.{names[0]}" if single else f"{cls}.{names[0]}..{names[-1]}"

    def encode(obj: Any, out: list[bytes]) -> None:
        values = getter(obj)
        try:
            out.append(packer.pack(values) if single else packer.pack(*values))
        except struct.error as exc:
            raise CodecError(f"cannot encode {where} = {values!r}: {exc}") from exc

    def decode(data: bytes, offset: int) -> tuple[Any, int]:
        try:
            values = packer.unpack_from(data, offset)
        except struct.error:
            raise _truncated(where, data, offset) from None
        if bools:
            checked = list(values)
            for i in bools:
                if checked[i] > 1:
                    raise CodecError(
                        f"{cls}.{names[i]} = byte {checked[i]}: expected a bool (0 or 1)"
                    )
                checked[i] = bool(checked[i])
            values = tuple(checked)
        return values, offset + packer.size

    return encode, decode


def _str_field(where: str) -> tuple[Encoder, Decoder]:
    def encode(obj: str, out: list[bytes]) -> None:
        if not isinstance(obj, str):
            raise CodecError(f"cannot encode {where} = {obj!r}: expected a string")
        raw = obj.encode("utf-8")
        out.append(_U32.pack(len(raw)))
        out.append(raw)

    def decode(data: bytes, offset: int) -> tuple[Any, int]:
        try:
            (length,) = _U32.unpack_from(data, offset)
        except struct.error:
            raise _truncated(where, data, offset) from None
        start = offset + 4
        end = start + length
        if end > len(data):
            raise _truncated(where, data, offset)
        try:
            return data[start:end].decode("utf-8"), end
        except UnicodeDecodeError as exc:
            raise CodecError(f"{where}: not UTF-8 text ({exc})") from None

    return encode, decode


def _float_tuple_field(where: str) -> tuple[Encoder, Decoder]:
    def encode(obj: tuple[float, ...], out: list[bytes]) -> None:
        try:
            out.append(_U32.pack(len(obj)) + struct.pack(f"<{len(obj)}d", *obj))
        except (struct.error, TypeError) as exc:
            raise CodecError(f"cannot encode {where} = {obj!r}: {exc}") from exc

    def decode(data: bytes, offset: int) -> tuple[Any, int]:
        try:
            (count,) = _U32.unpack_from(data, offset)
            values = struct.unpack_from(f"<{count}d", data, offset + 4)
        except struct.error:
            raise _truncated(where, data, offset) from None
        return values, offset + 4 + 8 * count

    return encode, decode


def _optional(where: str, inner: tuple[Encoder, Decoder]) -> tuple[Encoder, Decoder]:
    inner_encode, inner_decode = inner

    def encode(obj: Any, out: list[bytes]) -> None:
        out.append(b"\x00" if obj is None else b"\x01")
        if obj is not None:
            inner_encode(obj, out)

    def decode(data: bytes, offset: int) -> tuple[Any, int]:
        if offset >= len(data):
            raise _truncated(where, data, offset)
        flag = data[offset]
        if flag > 1:
            raise CodecError(f"{where}: presence flag {flag}, expected 0 or 1")
        return (None, offset + 1) if flag == 0 else inner_decode(data, offset + 1)

    return encode, decode


def _field(tp: Any, where: str) -> tuple[tuple[Encoder, Decoder], str]:
    """The (encoder, decoder) of a variable-size field and its schema text."""
    if tp is str:
        return _str_field(where), "str"
    origin = get_origin(tp)
    if origin is tuple:
        args = get_args(tp)
        if args == (float, Ellipsis):
            return _float_tuple_field(where), "tuple[float,...]"
        raise TypeError(f"{where}: the codec carries tuple[float, ...] only, not {tp}")
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if len(args) == 2 and type(None) in args:
            inner_tp = args[0] if args[1] is type(None) else args[1]
            if inner_tp in _FIXED:
                raise TypeError(f"{where}: optional numbers are not supported ({tp})")
            inner, text = _field(inner_tp, where)
            return _optional(where, inner), f"{text}|None"
        raise TypeError(f"{where}: the codec carries `X | None` unions only, not {tp}")
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        spec = _spec(tp)
        return (spec.encode_body, spec.decode_body), spec.schema_text
    raise TypeError(f"{where}: the codec cannot carry a field of type {tp}")


def _compile(
    cls: type, layout: list[tuple[str, list[str], str, Any]]
) -> tuple[Encoder, Decoder] | None:
    """Straight-line encode/decode functions for one class, as `dataclasses` builds `__init__`.

    They check only what is cheap (lengths, bool bytes, UTF-8) and raise anything;
    `encode`/`decode` then rerun the per-field path, which says what was wrong.
    None for layouts (optionals) that only the per-field path handles.
    """
    if any(kind == "" for kind, *_ in layout):
        return None
    env: dict[str, Any] = {"CLS": cls, "U32": _U32, "unpack_from": struct.unpack_from}
    env["pack"], env["NEW"] = struct.pack, object.__new__
    fields: list[str] = []
    enc = ["def encode_body(o, out):"]
    dec = ["def decode_body(data, off):"]
    values: list[str] = []
    for i, (kind, names, codes, nested) in enumerate(layout):
        if kind == "fixed":
            packer = env[f"S{i}"] = struct.Struct("<" + codes)
            local = [f"v{len(values) + k}" for k in range(len(names))]
            values += local
            fields += names
            enc.append(f"    out.append(S{i}.pack({', '.join('o.' + n for n in names)}))")
            dec.append(f"    ({', '.join(local)},) = S{i}.unpack_from(data, off)")
            dec.append(f"    off += {packer.size}")
            for var, code in zip(local, codes, strict=True):
                if code == "B":
                    dec.append(f"    if {var} > 1: raise ValueError('bool byte')")
                    dec.append(f"    {var} = {var} == 1")
            continue
        (name,) = names
        var = f"v{len(values)}"
        values.append(var)
        fields.append(name)
        if kind == "str":
            enc.append(f"    s = o.{name}.encode('utf-8')")
            enc.append("    out.append(U32.pack(len(s)))")
            enc.append("    out.append(s)")
            dec.append("    (n,) = U32.unpack_from(data, off)")
            dec.append("    end = off + 4 + n")
            dec.append("    if end > len(data): raise ValueError('truncated')")
            dec.append(f"    {var} = data[off + 4:end].decode('utf-8')")
            dec.append("    off = end")
        elif kind == "floats":
            enc.append(f"    t = o.{name}")
            enc.append("    out.append(U32.pack(len(t)) + pack('<%dd' % len(t), *t))")
            dec.append("    (n,) = U32.unpack_from(data, off)")
            dec.append(f"    {var} = unpack_from('<%dd' % n, data, off + 4)")
            dec.append("    off += 4 + 8 * n")
        else:
            env[f"E{i}"], env[f"D{i}"] = nested.fast_encode, nested.fast_decode
            enc.append(f"    E{i}(o.{name}, out)")
            dec.append(f"    {var}, off = D{i}(data, off)")
    enc.append("    return None")
    # Filled as pickle restores an instance: the frozen __init__'s per-field
    # object.__setattr__ calls were half of the decode time; __post_init__ still runs.
    dec.append("    obj = NEW(CLS)")
    assignments = ", ".join(f"{n}={v}" for n, v in zip(fields, values, strict=True))
    dec.append(f"    obj.__dict__.update({assignments})")
    if hasattr(cls, "__post_init__"):
        dec.append("    obj.__post_init__()")
    dec.append("    return obj, off")
    exec("\n".join(enc) + "\n\n" + "\n".join(dec), env)
    return env["encode_body"], env["decode_body"]


class _Spec:
    """The compiled encoder/decoder of one dataclass."""

    def __init__(self, cls: type) -> None:
        self.cls = cls
        name = cls.__name__
        hints = get_type_hints(cls)
        parts: list[tuple[Encoder, Decoder, bool, Callable[[Any], Any] | None]] = []
        layout: list[tuple[str, list[str], str, _Spec | None]] = []
        schema: list[str] = []
        run_names: list[str] = []
        run_codes = ""

        def close_run() -> None:
            nonlocal run_names, run_codes
            if run_names:
                enc, dec = _fixed_run(name, run_names, run_codes)
                parts.append((enc, dec, len(run_names) > 1, None))
                layout.append(("fixed", run_names, run_codes, None))
                run_names, run_codes = [], ""

        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            if tp in _FIXED:
                run_names.append(f.name)
                run_codes += _FIXED[tp]
                schema.append(f"{f.name}:{tp.__name__}")
                continue
            close_run()
            (enc, dec), text = _field(tp, f"{name}.{f.name}")
            parts.append((enc, dec, False, operator.attrgetter(f.name)))
            schema.append(f"{f.name}:{text}")
            nested = _SPECS.get(tp) if isinstance(tp, type) else None
            kind = (
                "nested" if nested else {"str": "str", "tuple[float,...]": "floats"}.get(text, "")
            )
            layout.append((kind, [f.name], "", nested))
        close_run()
        self.parts = parts
        fast = _compile(cls, layout)
        self.fast_encode, self.fast_decode = fast or (self.encode_body, self.decode_body)
        self.schema_text = f"{name}({','.join(schema)})"
        self.schema = zlib.crc32(self.schema_text.encode())
        raw_name = name.encode("ascii")
        self.header = _HEADER.pack(MAGIC, CODEC_VERSION, len(raw_name)) + raw_name
        self.header += _U32.pack(self.schema)

    def encode_body(self, obj: Any, out: list[bytes]) -> None:
        for enc, _, _, getter in self.parts:
            enc(obj if getter is None else getter(obj), out)

    def decode_body(self, data: bytes, offset: int) -> tuple[Any, int]:
        values: list[Any] = []
        for _, dec, many, getter in self.parts:
            value, offset = dec(data, offset)
            if many:
                values.extend(value)
            elif getter is None:
                values.append(value[0])
            else:
                values.append(value)
        try:
            return self.cls(*values), offset
        except (ValueError, TypeError) as exc:
            raise CodecError(f"invalid {self.cls.__name__}: {exc}") from exc


_SPECS: dict[type, _Spec] = {}


def _spec(cls: type) -> _Spec:
    spec = _SPECS.get(cls)
    if spec is None:
        spec = _SPECS[cls] = _Spec(cls)
    return spec


_BY_TYPE: dict[type, _Spec] = {cls: _spec(cls) for cls in EVENT_TYPES.values()}
_BY_NAME: dict[bytes, _Spec] = {
    name.encode("ascii"): _BY_TYPE[cls] for name, cls in EVENT_TYPES.items()
}


def encode(event: RobotEvent) -> bytes:
    """Serialise one event of a type in `EVENT_TYPES` (else CodecError)."""
    spec = _BY_TYPE.get(type(event))
    if spec is None:
        known = ", ".join(EVENT_TYPES)
        raise CodecError(f"cannot encode {type(event).__qualname__}: not an event type ({known})")
    out = [spec.header]
    try:
        spec.fast_encode(event, out)
    except Exception:
        # Re-encode with the checking encoder, which names the offending field.
        out = [spec.header]
        try:
            spec.encode_body(event, out)
        except (AttributeError, TypeError) as exc:
            raise CodecError(f"cannot encode {spec.cls.__name__}: {exc}") from exc
    return b"".join(out)


def decode(data: bytes) -> RobotEvent:
    """Parse and validate one payload; anything malformed raises CodecError."""
    try:
        magic, version, name_length = _HEADER.unpack_from(data, 0)
    except struct.error:
        raise CodecError(f"payload of {len(data)} bytes is too short for a header") from None
    if magic != MAGIC:
        raise CodecError(f"payload starts with {bytes(data[:2])!r}: expected {MAGIC!r}")
    if version != CODEC_VERSION:
        raise CodecError(f"payload codec version {version}: expected {CODEC_VERSION}")
    name_end = 4 + name_length
    name = bytes(data[4:name_end])
    spec = _BY_NAME.get(name)
    if spec is None:
        shown = name.decode("ascii", "replace")
        raise CodecError(f"payload type {shown!r}: expected one of {', '.join(EVENT_TYPES)}")
    try:
        (schema,) = _U32.unpack_from(data, name_end)
    except struct.error:
        raise _truncated(spec.cls.__name__, data, name_end) from None
    if schema != spec.schema:
        raise CodecError(
            f"payload {spec.cls.__name__} has schema {schema:#010x}, expected {spec.schema:#010x}"
            f" = {spec.schema_text} (the sender's event class differs)"
        )
    try:
        event, end = spec.fast_decode(data, name_end + 4)
    except Exception:
        # Re-read with the checking decoder, which names what is wrong.
        event, end = spec.decode_body(data, name_end + 4)
    if end != len(data):
        raise CodecError(
            f"payload {spec.cls.__name__} has {len(data) - end} trailing bytes after its fields"
        )
    result: RobotEvent = event
    return result
