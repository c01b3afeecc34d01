"""How a message class becomes a wire layout (device/PROTOCOL.md §3).

A message is a frozen dataclass whose fields are listed once, in wire
order, with their wire code in the annotation (``U8``, ``U16``, ``U32``,
``F32``, ``C32``; an :class:`~enum.IntEnum` annotation is a ``u8``). The
:func:`message` decorator reads that list and derives everything else from
it: the ``struct`` format, the payload size, a compiled encoder and decoder,
and the lines of the canonical description that the protocol hash is taken
over. So the layout, the codec and the hash cannot disagree, as in the C++
(``wire.hpp``), where each struct's ``fields()`` plays the same part.

Checks, exactly as §3 and the C++ ``wire::Reader`` make them: enumerations
within their listed values; text printable ASCII, NUL-padded, last byte
NUL; and, in host -> device messages only, every float finite (a NaN limit
compares false with everything and would slip past every check). Reports
may carry non-finite floats: they say what the device measured.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable
from enum import IntEnum
from operator import attrgetter
from typing import Annotated, Any, ClassVar, NamedTuple, get_args, get_origin, get_type_hints

from .errors import DecodeError, EncodeError

__all__ = ["C32", "F32", "U8", "U16", "U32", "Message", "WireField", "message", "message_classes"]

U8 = Annotated[int, "u8"]
U16 = Annotated[int, "u16"]
U32 = Annotated[int, "u32"]
F32 = Annotated[float, "f32"]
C32 = Annotated[str, "c32"]

_STRUCT_CODE = {"u8": "B", "u16": "H", "u32": "I", "f32": "f"}
_STOP_TYPES = frozenset({0x10, 0x11, 0x15})  # estop, hold, discomfort


class WireField(NamedTuple):
    name: str
    code: str  # u8 u16 u32 f32 cN, as in the canonical description
    enum: type[IntEnum] | None = None


class Message:
    """Base of every message class; see :func:`message` for the class
    attributes each one gets."""

    __slots__ = ()
    TYPE: ClassVar[int]
    NAME: ClassVar[str]
    FIELDS: ClassVar[tuple[WireField, ...]]
    PAYLOAD_BYTES: ClassVar[int]  # type byte included
    BODY: ClassVar[struct.Struct]  # the fields after the type byte, from FIELDS
    HOST_TO_DEVICE: ClassVar[bool]
    REALTIME: ClassVar[bool]  # acted on at once, not put in the motion queue
    STOP: ClassVar[bool]  # never starts motion (discomfort backs off); may overtake at the device (§5.4)
    _encode: ClassVar[Callable[[Any], bytes]]
    _decode: ClassVar[Callable[[bytes], Any]]

    def encode(self) -> bytes:
        """This message's payload (type byte first)."""
        return type(self)._encode(self)


_REGISTRY: dict[int, type[Message]] = {}


def message_classes() -> dict[int, type[Message]]:
    """Every message class by type id, in type-id order."""
    return dict(sorted(_REGISTRY.items()))


def message(type_id: int, name: str) -> Callable[[type], type]:
    """Makes a frozen, slotted dataclass of ``cls`` and gives it its wire
    layout, codec and class attributes; registers it by type id."""

    def wrap(cls: type) -> type:
        if type_id in _REGISTRY:
            raise TypeError(f"type id 0x{type_id:02x} is taken by {_REGISTRY[type_id].__name__}")
        cls = dataclasses.dataclass(frozen=True, slots=True)(cls)
        hints = get_type_hints(cls, include_extras=True)
        layout = tuple(_wire_field(f.name, hints[f.name]) for f in dataclasses.fields(cls))
        cls.TYPE = type_id
        cls.NAME = name
        cls.FIELDS = layout
        cls.HOST_TO_DEVICE = type_id < 0x80
        cls.REALTIME = 0x10 <= type_id <= 0x1F
        cls.STOP = type_id in _STOP_TYPES
        body = struct.Struct("<" + "".join(_struct_code(f.code) for f in layout))
        cls.PAYLOAD_BYTES = 1 + body.size
        cls.BODY = body
        cls._encode = staticmethod(_compile_encoder(cls, layout, body))
        cls._decode = staticmethod(_compile_decoder(cls, layout, body))
        _REGISTRY[type_id] = cls
        return cls

    return wrap


def _wire_field(name: str, hint: Any) -> WireField:
    if get_origin(hint) is Annotated:
        return WireField(name, get_args(hint)[1])
    if isinstance(hint, type) and issubclass(hint, IntEnum):
        return WireField(name, "u8", hint)
    raise TypeError(f"field {name}: annotate with U8/U16/U32/F32/C32 or an IntEnum, not {hint!r}")


def _struct_code(code: str) -> str:
    return f"{code[1:]}s" if code.startswith("c") else _STRUCT_CODE[code]


def _getter(names: list[str]) -> Callable[[Any], tuple]:
    if not names:
        return lambda _: ()
    if len(names) == 1:  # attrgetter of one name returns the value, not a tuple
        only = names[0]
        return lambda m: (getattr(m, only),)
    return attrgetter(*names)


def _compile_encoder(cls: type, layout: tuple[WireField, ...], body: struct.Struct) -> Callable[[Any], bytes]:
    get = _getter([f.name for f in layout])
    full = struct.Struct("<B" + body.format[1:])
    texts = [(i, int(f.code[1:])) for i, f in enumerate(layout) if f.code.startswith("c")]
    enums = [(i, f.enum) for i, f in enumerate(layout) if f.enum is not None]
    finite = [i for i, f in enumerate(layout) if f.code == "f32" and cls.TYPE < 0x80]
    type_id = cls.TYPE

    def encode(msg: Any) -> bytes:
        values = get(msg)
        if texts or enums or finite:
            values = list(values)
            for i, size in texts:
                values[i] = _encode_text(layout[i].name, values[i], size)
            for i, enum in enums:
                if values[i] not in enum._value2member_map_:
                    raise EncodeError(f"{cls.NAME}.{layout[i].name}: {values[i]!r} is not a {enum.__name__}")
            for i in finite:
                if not isinstance(values[i], (int, float)) or not math.isfinite(values[i]):
                    raise EncodeError(f"{cls.NAME}.{layout[i].name}: {values[i]!r} is not a finite number")
        try:
            return full.pack(type_id, *values)
        except (struct.error, OverflowError) as error:
            raise EncodeError(_name_the_field(cls.NAME, layout, values, error)) from None

    return encode


def _name_the_field(message_name: str, layout: tuple[WireField, ...], values: Any, error: Exception) -> str:
    # struct says what went wrong but not where; find the field (error path only).
    for field, value in zip(layout, values):
        try:
            struct.pack("<" + _struct_code(field.code), value)
        except (struct.error, OverflowError) as field_error:
            return f"{message_name}.{field.name}: {value!r} does not fit {field.code} ({field_error})"
    return f"{message_name}: {error}"


def _compile_decoder(cls: type, layout: tuple[WireField, ...], body: struct.Struct) -> Callable[[bytes], Any]:
    texts = [i for i, f in enumerate(layout) if f.code.startswith("c")]
    enums = [(i, f.enum._value2member_map_) for i, f in enumerate(layout) if f.enum is not None]
    finite = [i for i, f in enumerate(layout) if f.code == "f32" and cls.TYPE < 0x80]
    unpack_from = body.unpack_from

    if not (texts or enums or finite):
        return lambda payload: cls(*unpack_from(payload, 1))

    def decode(payload: bytes) -> Any:
        values = list(unpack_from(payload, 1))
        for i, members in enums:
            member = members.get(values[i])
            if member is None:
                raise DecodeError("malformed", f"{cls.NAME}.{layout[i].name}: {values[i]} is not a listed value")
            values[i] = member
        for i in texts:
            values[i] = _decode_text(cls.NAME, layout[i].name, values[i])
        for i in finite:
            if not math.isfinite(values[i]):
                raise DecodeError("malformed", f"{cls.NAME}.{layout[i].name}: a command must not carry {values[i]}")
        return cls(*values)

    return decode


def _printable(raw: bytes) -> bool:
    return all(0x20 <= c <= 0x7E for c in raw)


def _encode_text(field: str, value: Any, size: int) -> bytes:
    if not isinstance(value, str):
        raise EncodeError(f"{field}: {value!r} is not text")
    raw = value.encode("ascii") if value.isascii() else b""
    if len(raw) >= size or not _printable(raw) or len(raw) != len(value):
        raise EncodeError(f"{field}: {value!r} is not printable ASCII of at most {size - 1} characters")
    return raw  # struct pads with NULs


def _decode_text(message_name: str, field: str, raw: bytes) -> str:
    text, nul, rest = raw.partition(b"\0")
    if not nul or rest.strip(b"\0") or not _printable(text):
        raise DecodeError("malformed", f"{message_name}.{field}: not printable ASCII padded with NULs")
    return text.decode("ascii")
