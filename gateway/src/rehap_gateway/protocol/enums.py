"""Enumerations of the device protocol (device/PROTOCOL.md §4).

Every enumeration travels as one byte; a value outside the listed ones makes
a message malformed. The numbers are on the wire and never change: they
are ``device/core/protocol/message_types.hpp``'s and, for
:class:`DeviceState`, ``device/core/device/device_state.hpp``'s.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["Controller", "DeviceState", "MessageType", "NakReason", "RejectReason"]


class MessageType(IntEnum):
    """A payload's first byte. The high bit gives the direction."""

    # host -> device, through the reliable channel
    IDENTIFY_REQUEST = 0x01
    HOST_HEARTBEAT = 0x02
    SET_REPORT_RATE = 0x03
    CONFIGURE = 0x04
    QUEUE_SEGMENT = 0x05
    # host -> device realtime commands: acted on at once, never queued
    ESTOP = 0x10
    HOLD = 0x11
    RESUME = 0x12
    CANCEL = 0x13
    CLEAR_FAULT = 0x14
    DISCOMFORT = 0x15
    UNLOCK = 0x16
    SET_POSITION = 0x17
    # device -> host, never resent
    ACK = 0x80
    NAK = 0x81
    IDENTIFY_RESPONSE = 0x82
    DEVICE_HEARTBEAT = 0x83
    STATE_REPORT = 0x84
    # device -> host events, numbered by event_index so losses show
    FAULT_RAISED = 0xA0
    RESISTANCE_DETECTED = 0xA1
    SEGMENT_COMPLETED = 0xA2
    HOLD_REACHED = 0xA3
    COMMAND_REJECTED = 0xA4
    POSITION_SET = 0xA5


class DeviceState(IntEnum):
    """BOOT -> LOCKED -> IDLE <-> RUNNING <-> HELD; FAULT from anywhere,
    latched until cleared, and then LOCKED (DESIGN §6)."""

    BOOT = 0
    LOCKED = 1
    IDLE = 2
    RUNNING = 3
    HELD = 4
    FAULT = 5


class Controller(IntEnum):
    PAPER = 0  # the paper's fuzzy PD, kept for side-by-side comparison
    REHAP = 1


class NakReason(IntEnum):
    BAD_FRAME = 1  # a frame failed length, sync or CRC
    OUT_OF_ORDER = 2  # a good frame whose seq was ahead: one was lost


class RejectReason(IntEnum):
    """Why the device refused a delivered command (it acked the frame; it
    will not act on it). A rejected command changes nothing."""

    UNKNOWN_TYPE = 1
    MALFORMED = 2
    WRONG_STATE = 3
    OUT_OF_LIMITS = 4
    QUEUE_FULL = 5
    CONFIG_CRC_MISMATCH = 6
    FAULT_MISMATCH = 7
    OUT_OF_RANGE = 8
    POSITION_UNKNOWN = 9  # unlock refused: the joint angles are not known (set_position)
