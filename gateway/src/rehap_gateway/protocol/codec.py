"""Payload encode and decode for every message (device/PROTOCOL.md §4).

A payload is one message: its type byte, then its fields with no padding.
:func:`decode_payload` picks the class by the type byte and checks the
exact length and every field (``layout.py``); it raises :class:`DecodeError`
with the vectors' status (``empty``, ``unknown_type``, ``malformed``) and
never anything else, whatever bytes it is given. Decoding checks form, not
meaning: a well-formed segment beyond the limits decodes fine and the
device rejects it.

``configure`` carries its own CRC-32 over its content (§4.2): build one
with :func:`seal_configure` after filling every other field.
"""

from __future__ import annotations

import dataclasses

from .checksum import crc32
from .errors import DecodeError
from .frame import Frame, encode_frame
from .layout import Message, message_classes
from .messages import Configure
from .report_fast import STATE_REPORT_PAYLOAD_BYTES, STATE_REPORT_TYPE, decode_state_report

__all__ = [
    "MESSAGE_CLASSES",
    "configure_content_crc",
    "configure_crc_ok",
    "decode_frame",
    "decode_payload",
    "encode_message_frame",
    "encode_payload",
    "seal_configure",
]

# Importing .messages above filled the registry; every class, by type id.
MESSAGE_CLASSES: dict[int, type[Message]] = message_classes()


def encode_payload(message: Message) -> bytes:
    """The payload of ``message``; :class:`EncodeError` if a value does not fit."""
    return message.encode()


def encode_message_frame(seq: int, message: Message) -> bytes:
    """``message`` as a whole frame with sequence byte ``seq``."""
    return encode_frame(seq, message.encode())


def decode_payload(payload: bytes | bytearray | memoryview) -> Message:
    """The message ``payload`` holds; :class:`DecodeError` if it holds none."""
    payload = bytes(payload)
    if not payload:
        raise DecodeError("empty", "a payload needs at least its type byte")
    cls = MESSAGE_CLASSES.get(payload[0])
    if cls is None:
        raise DecodeError("unknown_type", f"no message has type 0x{payload[0]:02x}")
    if len(payload) != cls.PAYLOAD_BYTES:
        raise DecodeError("malformed", f"{cls.NAME} is {cls.PAYLOAD_BYTES} bytes, not {len(payload)}")
    return cls._decode(payload)


def decode_frame(frame: Frame) -> Message:
    """The message a good frame carries; a state report (100 a second)
    takes the fast path of ``report_fast.py``, which decodes it alike."""
    payload = frame.payload
    if len(payload) == STATE_REPORT_PAYLOAD_BYTES and payload[0] == STATE_REPORT_TYPE:
        return decode_state_report(payload)
    return decode_payload(payload)


def configure_content_crc(configure: Configure) -> int:
    """CRC-32 of the configure payload's bytes before ``config_crc``."""
    return crc32(configure.encode()[:-4])


def seal_configure(configure: Configure) -> Configure:
    """``configure`` with ``config_crc`` set from its content."""
    return dataclasses.replace(configure, config_crc=configure_content_crc(configure))


def configure_crc_ok(configure: Configure) -> bool:
    return configure.config_crc == configure_content_crc(configure)
