"""The protocol hash (device/PROTOCOL.md §6).

The canonical description is ASCII text: a header line with the frame
parameters, then one line per message in type order (two lowercase hex
digits, the name, then `` field:code`` for each field), every line ending
in ``\\n``. The protocol hash is its 32-bit FNV-1a.

It is computed here from this package's own message tables, exactly as the
firmware computes its own from its codec's field lists, so both ends hash
what they actually speak; the host refuses to run a job when the device's
``identify_response.protocol_hash`` differs. Never hard-code the value:
the test compares it with the shared vectors (``0x2af30673`` for this
version), which is what proves the two tables agree.
"""

from __future__ import annotations

from .checksum import fnv1a32
from .codec import MESSAGE_CLASSES
from .errors import ProtocolError
from .frame import MAX_FRAME_BYTES
from .messages import IdentifyResponse
from .sender import WINDOW_FRAMES

__all__ = ["PROTOCOL_HASH", "ProtocolMismatch", "check_identity", "protocol_description", "protocol_hash"]


def protocol_description() -> str:
    """The canonical description of the frame parameters and every layout."""
    lines = [f"rehap-protocol max_frame_bytes={MAX_FRAME_BYTES} window_frames={WINDOW_FRAMES} crc16=mcrf4xx-le sync=7e"]
    for type_id, cls in MESSAGE_CLASSES.items():
        lines.append(" ".join([f"{type_id:02x}", cls.NAME] + [f"{f.name}:{f.code}" for f in cls.FIELDS]))
    return "\n".join(lines) + "\n"


def protocol_hash() -> int:
    """FNV-1a 32 of :func:`protocol_description`."""
    return fnv1a32(protocol_description().encode("ascii"))


PROTOCOL_HASH: int = protocol_hash()


class ProtocolMismatch(ProtocolError):
    """The device speaks another version of the protocol: go no further."""


def check_identity(response: IdentifyResponse) -> None:
    """Raises :class:`ProtocolMismatch` unless the device's identify_response
    names this protocol (hash, frame size and window). Diff the device's
    ``protocol_description()`` against ours to see what changed."""
    problems = []
    if response.protocol_hash != PROTOCOL_HASH:
        problems.append(f"protocol hash 0x{response.protocol_hash:08x}, ours is 0x{PROTOCOL_HASH:08x}")
    if response.max_frame_bytes != MAX_FRAME_BYTES:
        problems.append(f"max_frame_bytes {response.max_frame_bytes}, ours is {MAX_FRAME_BYTES}")
    if response.window_frames != WINDOW_FRAMES:
        problems.append(f"window_frames {response.window_frames}, ours is {WINDOW_FRAMES}")
    if problems:
        raise ProtocolMismatch(f"{response.firmware_version!r}: " + "; ".join(problems))
