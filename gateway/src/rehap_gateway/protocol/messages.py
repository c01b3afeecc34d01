"""Every message of the device protocol, one frozen dataclass each
(device/PROTOCOL.md §4; the same tables as ``message_types.hpp``).

Fields are listed in wire order with their wire code; names carry their
units exactly as in the spec and the C++ (``femur_min_deg``,
``duration_ms``, ``device_time_us``). Enumerations are decoded to their
``IntEnum`` (they compare equal to plain numbers). Each class has
``TYPE``, ``NAME``, ``FIELDS``, ``PAYLOAD_BYTES`` and the flags
``HOST_TO_DEVICE``, ``REALTIME`` (acted on at once, never queued) and
``STOP`` (never starts motion; may overtake, §5.4), and ``.encode()`` gives its payload;
``codec.py`` decodes any payload to the right class.

Every host -> device message travels through the reliable channel
(``sender.py``); device -> host messages are never resent, which is why
reports carry sticky counters and events an ``event_index`` (§5.5).
"""

from __future__ import annotations

from .enums import Controller, DeviceState, NakReason, RejectReason
from .layout import C32, F32, U8, U16, U32, Message, message

__all__ = [
    "Ack",
    "Cancel",
    "ClearFault",
    "CommandRejected",
    "Configure",
    "DeviceHeartbeat",
    "DeviceMessage",
    "Discomfort",
    "Estop",
    "Event",
    "FaultRaised",
    "Hold",
    "HoldReached",
    "HostHeartbeat",
    "HostMessage",
    "IdentifyRequest",
    "IdentifyResponse",
    "Nak",
    "QueueSegment",
    "ResistanceDetected",
    "Resume",
    "PositionSet",
    "SegmentCompleted",
    "SetPosition",
    "SetReportRate",
    "StateReport",
    "Unlock",
    "FEMUR_MASK",
    "TIBIA_MASK",
    "NO_SEGMENT",
]

NO_SEGMENT = 0  # segment id 0 means "no segment"; hosts number segments from 1
FEMUR_MASK = 0x01  # resistance_detected.link_mask bits
TIBIA_MASK = 0x02


class HostMessage(Message):
    """A host -> device command (type < 0x80)."""

    __slots__ = ()


class DeviceMessage(Message):
    """A device -> host message (type >= 0x80). Its frame's seq byte is the
    device's next expected host seq, so every one also acknowledges."""

    __slots__ = ()


class Event(DeviceMessage):
    """A device event: ``event_index`` is 1 for the first since boot and
    counts every event of every type, so a gap shows a lost one."""

    __slots__ = ()


# --------------------------------------------------------------------------
# Host -> device


@message(0x01, "identify_request")
class IdentifyRequest(HostMessage):
    """Opens (or re-opens) a session; with a new ``session_nonce`` accepted
    whatever its seq (§5.2). The same nonce again is answered again but never
    rewinds the device's sequence. :class:`HostSender` picks a random nonce
    per session; the identify_response echoes it."""

    session_nonce: U32 = 0


@message(0x02, "host_heartbeat")
class HostHeartbeat(HostMessage):
    """Sent when the host has sent nothing for 100 ms (§5.6)."""

    host_time_ms: U32  # the host's clock, for traces only


@message(0x03, "set_report_rate")
class SetReportRate(HostMessage):
    report_rate_hz: U16  # 0 stops state reports (heartbeats go on); default 100


@message(0x04, "configure")
class Configure(HostMessage):
    """The patient's limits and the controller. ``config_crc`` is the CRC-32
    of the payload before it; build one with ``codec.seal_configure``."""

    femur_min_deg: F32
    femur_max_deg: F32
    femur_max_speed_deg_s: F32
    tibia_min_deg: F32
    tibia_max_deg: F32
    tibia_max_speed_deg_s: F32
    controller: Controller
    patient_height_m: F32
    patient_weight_kg: F32
    resistance_sensitivity: F32  # 0 = off .. 1 = most sensitive
    config_crc: U32


@message(0x05, "queue_segment")
class QueueSegment(HostMessage):
    """One motion along the trajectory of DESIGN §3 in exactly duration_ms."""

    segment_id: U32  # from 1 up; 0 is refused
    duration_ms: U32
    femur_start_deg: F32  # must continue the previous segment (or the held position)
    femur_end_deg: F32
    tibia_start_deg: F32
    tibia_end_deg: F32


@message(0x10, "estop")
class Estop(HostMessage):
    """Motors off at once, FAULT. A stop."""


@message(0x11, "hold")
class Hold(HostMessage):
    """Decelerate and hold position, HELD. A stop."""


@message(0x12, "resume")
class Resume(HostMessage):
    """HELD -> RUNNING."""


@message(0x13, "cancel")
class Cancel(HostMessage):
    """Drop the queue, stop, IDLE."""


@message(0x14, "clear_fault")
class ClearFault(HostMessage):
    """Clears the latched fault only if it is ``fault_code``; then LOCKED."""

    fault_code: U16


@message(0x15, "discomfort")
class Discomfort(HostMessage):
    """The patient's "stop, it hurts": during a job the device backs the leg
    off (up to 5 deg) and then holds, as for felt resistance. A stop."""


@message(0x16, "unlock")
class Unlock(HostMessage):
    """LOCKED -> IDLE, only under the configuration the host names."""

    config_crc: U32


@message(0x17, "set_position")
class SetPosition(HostMessage):
    """Re-references the joint angles after the therapist confirmed the leg's
    pose: the links are at these angles now. Only in LOCKED; the one way to
    make a lost position valid again (FAULTS.md, "Position")."""

    femur_deg: F32
    tibia_deg: F32


# --------------------------------------------------------------------------
# Device -> host


@message(0x80, "ack")
class Ack(DeviceMessage):
    """A frame was delivered in order, or was a duplicate of one."""


@message(0x81, "nak")
class Nak(DeviceMessage):
    reason: NakReason


@message(0x82, "identify_response")
class IdentifyResponse(DeviceMessage):
    protocol_hash: U32  # the host refuses to go on if it differs from its own
    boot_id: U32  # random per boot: a new value means the device was reset
    queue_capacity: U8
    max_frame_bytes: U8
    window_frames: U8
    firmware_version: C32
    session_nonce: U32 = 0  # the identify_request's, echoed
    position_valid: U8 = 0  # 1: joint angles known; 0: unlock refused until set_position


@message(0x83, "device_heartbeat")
class DeviceHeartbeat(DeviceMessage):
    """Every 100 ms whatever else flows (so a reset shows even with reports off)."""

    device_time_us: U32
    boot_id: U32
    state: DeviceState
    position_valid: U8 = 0  # as in identify_response


@message(0x84, "state_report")
class StateReport(DeviceMessage):
    """A complete snapshot at report_rate_hz; the next replaces a lost one.
    The counters from ``frames_accepted`` on are sticky: they only count up
    from boot, wrapping at 2**32."""

    device_time_us: U32  # wraps every ~71.6 min: unwrap on the host
    state: DeviceState
    queue_credits: U8  # free motion queue slots
    fault_code: U16  # latched fault (core/safety's codes, faults.py), 0 = none
    config_crc: U32  # active configuration, 0 = none yet
    segment_id: U32  # executing segment, 0 = none
    segment_elapsed_ms: U32  # time into it: exact job progress
    femur_reference_deg: F32
    femur_position_deg: F32
    femur_velocity_deg_s: F32
    femur_output_duty: F32  # -1..1
    tibia_reference_deg: F32
    tibia_position_deg: F32
    tibia_velocity_deg_s: F32
    tibia_output_duty: F32
    frames_accepted: U32
    bad_frames: U32
    naks_sent: U32
    overruns: U32
    tx_dropped: U32
    faults_raised: U32
    events_emitted: U32  # = event_index of the latest event
    commands_rejected: U32
    last_completed_segment_id: U32
    position_valid: U8 = 0  # as in identify_response


@message(0xA0, "fault_raised")
class FaultRaised(Event):
    event_index: U32
    device_time_us: U32
    fault_code: U16
    femur_deg: F32
    tibia_deg: F32


@message(0xA1, "resistance_detected")
class ResistanceDetected(Event):
    event_index: U32
    device_time_us: U32
    link_mask: U8  # FEMUR_MASK | TIBIA_MASK
    femur_deg: F32
    tibia_deg: F32


@message(0xA2, "segment_completed")
class SegmentCompleted(Event):
    event_index: U32
    device_time_us: U32
    segment_id: U32


@message(0xA3, "hold_reached")
class HoldReached(Event):
    event_index: U32
    device_time_us: U32
    femur_deg: F32
    tibia_deg: F32


@message(0xA4, "command_rejected")
class CommandRejected(Event):
    event_index: U32
    device_time_us: U32
    rejected_type: U8  # the command's type byte, as received
    reason: RejectReason
    detail: U32  # segment_id for queue_segment, else the device's refusal code or 0


@message(0xA5, "position_set")
class PositionSet(Event):
    """A set_position took effect: the angles after and before."""

    event_index: U32
    device_time_us: U32
    femur_deg: F32
    tibia_deg: F32
    femur_was_deg: F32
    tibia_was_deg: F32
