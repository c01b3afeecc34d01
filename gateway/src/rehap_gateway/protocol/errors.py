"""The protocol layer's own exceptions: nothing else escapes it.

Every error a caller can provoke with bad input (a value that does not fit
its field, a payload that is not a message, a command the sender cannot
take now) is a :class:`ProtocolError`, so the link layer can catch one type
and log it with the reason. A corrupted byte stream is not an error at all:
the frame decoder counts it and resynchronises (``frame.py``).
"""

from __future__ import annotations

__all__ = ["DecodeError", "EncodeError", "ProtocolError", "SenderError"]


class ProtocolError(Exception):
    """Base of every error raised by ``rehap_gateway.protocol``."""


class EncodeError(ProtocolError, ValueError):
    """A message cannot be put on the wire as it is (a value out of its
    field's range, a non-finite float in a command, text that is too long
    or not printable ASCII, a payload too long for a frame)."""


class DecodeError(ProtocolError, ValueError):
    """A payload is not a valid message.

    ``status`` is the vectors' word for why (PROTOCOL.md §8): ``"empty"``
    (no type byte), ``"unknown_type"`` or ``"malformed"`` (a known type with
    the wrong length or an illegal field value).
    """

    def __init__(self, status: str, detail: str) -> None:
        super().__init__(f"{status}: {detail}")
        self.status = status
        self.detail = detail


class SenderError(ProtocolError):
    """The host sender cannot take a message now (no session open, its
    queue is full, or the message is not a host -> device command)."""
