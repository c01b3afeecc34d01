"""The device protocol of ``device/PROTOCOL.md``, host side, without I/O.

The link layer feeds the bytes it reads to a :class:`FrameDecoder`, hands
each good frame to :meth:`HostSender.on_frame` (every device frame also
acknowledges) and to :func:`decode_frame` for its message, calls
:meth:`HostSender.poll` as time passes, and writes whatever
:meth:`HostSender.data_to_send` returns. The modules, one concern each:

==================  ==========================================================
``checksum``        CRC-16/MCRF4XX (frames), CRC-32 (configure), FNV-1a (hash)
``frame``           frame encoder and the resynchronising streaming decoder
``enums``           message types, device states, nak and reject reasons
``layout``          how a dataclass becomes a wire layout and a codec
``messages``        one frozen dataclass per message, fields in wire order
``codec``           payload encode/decode by type byte; configure's CRC
``report_fast``     the 100 Hz state report's fast decode (same result)
``identity``        the canonical description and the protocol hash
``sender``          the host's reliable sender: window, RTO, go-back-N
``faults``          fault codes (generated from device/core/safety/faults.json)
``errors``          the only exceptions this package raises
==================  ==========================================================

The shared vectors (``device/vectors/protocol.json``) are the contract with
the C++ codec; ``tests/gateway/test_protocol_vectors.py`` passes all of them.
"""

from .checksum import crc16, crc32, fnv1a32
from .codec import (
    MESSAGE_CLASSES,
    configure_content_crc,
    configure_crc_ok,
    decode_frame,
    decode_payload,
    encode_message_frame,
    encode_payload,
    seal_configure,
)
from .enums import Controller, DeviceState, MessageType, NakReason, RejectReason
from .errors import DecodeError, EncodeError, ProtocolError, SenderError
from .faults import FAULTS, Fault, FaultCode, describe_fault, fault_name
from .frame import (
    MAX_FRAME_BYTES,
    MAX_PAYLOAD_BYTES,
    MIN_FRAME_BYTES,
    SYNC,
    Frame,
    FrameDecoder,
    FrameDecoderCounters,
    FrameError,
    encode_frame,
)
from .identity import PROTOCOL_HASH, ProtocolMismatch, check_identity, protocol_description, protocol_hash
from .layout import Message, WireField
from .messages import *  # noqa: F403 - every message class, listed in messages.__all__
from .messages import __all__ as _message_names
from .sender import (
    HEARTBEAT_PERIOD_MS,
    RETRANSMIT_INITIAL_MS,
    RETRANSMIT_MAX_MS,
    RETRANSMIT_MIN_MS,
    WINDOW_FRAMES,
    HostSender,
    HostSenderCounters,
)

__all__ = [
    "FAULTS",
    "HEARTBEAT_PERIOD_MS",
    "MAX_FRAME_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MESSAGE_CLASSES",
    "MIN_FRAME_BYTES",
    "PROTOCOL_HASH",
    "RETRANSMIT_INITIAL_MS",
    "RETRANSMIT_MAX_MS",
    "RETRANSMIT_MIN_MS",
    "SYNC",
    "WINDOW_FRAMES",
    "Controller",
    "DecodeError",
    "DeviceState",
    "EncodeError",
    "Fault",
    "FaultCode",
    "Frame",
    "FrameDecoder",
    "FrameDecoderCounters",
    "FrameError",
    "HostSender",
    "HostSenderCounters",
    "Message",
    "MessageType",
    "NakReason",
    "ProtocolError",
    "ProtocolMismatch",
    "RejectReason",
    "SenderError",
    "WireField",
    "check_identity",
    "configure_content_crc",
    "configure_crc_ok",
    "crc16",
    "crc32",
    "decode_frame",
    "decode_payload",
    "describe_fault",
    "encode_frame",
    "encode_message_frame",
    "encode_payload",
    "fault_name",
    "fnv1a32",
    "protocol_description",
    "protocol_hash",
    "seal_configure",
    *_message_names,
]
