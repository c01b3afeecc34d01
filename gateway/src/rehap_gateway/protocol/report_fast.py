"""The receive path's fast decode of the 100 Hz ``state_report``.

A state report is most of what the device sends, and the general decoder
(``codec.decode_payload``) spends most of its time in the frozen
dataclass's ``__init__`` (one ``object.__setattr__`` per field, 26 of
them) and in steps that other messages need (text fields, finiteness).
:func:`decode_state_report` unpacks with the struct the layout compiled
from ``StateReport.FIELDS`` (no second copy of the layout), maps the one
enumeration and fills the slots through their descriptors. It makes the
same object and raises the same :class:`DecodeError` as the general path;
``tests/gateway/test_protocol_report_fast.py`` checks that on random
reports and on the shared vectors.
"""

from __future__ import annotations

from .errors import DecodeError
from .messages import StateReport

__all__ = ["STATE_REPORT_PAYLOAD_BYTES", "STATE_REPORT_TYPE", "decode_state_report"]

STATE_REPORT_TYPE = StateReport.TYPE
STATE_REPORT_PAYLOAD_BYTES = StateReport.PAYLOAD_BYTES


def _compile() -> tuple:
    # What the general decoder would check beyond the struct must be only
    # enumerations; if the table ever grows a text field or becomes a
    # command (finite floats), this refuses at import rather than diverge.
    if StateReport.HOST_TO_DEVICE or any(f.code.startswith("c") for f in StateReport.FIELDS):
        raise TypeError("state_report gained a check the fast path does not make")
    enums = [(i, f.name, f.enum._value2member_map_) for i, f in enumerate(StateReport.FIELDS) if f.enum is not None]
    if len(enums) != 1:
        raise TypeError("the fast path maps exactly one enumeration (state)")
    setters = tuple(StateReport.__dict__[f.name].__set__ for f in StateReport.FIELDS)
    return StateReport.BODY.unpack_from, enums[0], setters


_UNPACK_FROM, (_ENUM_AT, _ENUM_NAME, _ENUM_MEMBERS), _SETTERS = _compile()
_new = object.__new__


def decode_state_report(payload: bytes) -> StateReport:
    """The state report ``payload`` holds (type byte and length already
    known to be a state report's); :class:`DecodeError` as the general path."""
    values = _UNPACK_FROM(payload, 1)
    member = _ENUM_MEMBERS.get(values[_ENUM_AT])
    if member is None:
        raise DecodeError("malformed", f"{StateReport.NAME}.{_ENUM_NAME}: {values[_ENUM_AT]} is not a listed value")
    report = _new(StateReport)
    for set_slot, value in zip(_SETTERS, values):
        set_slot(report, value)
    _SETTERS[_ENUM_AT](report, member)
    return report
