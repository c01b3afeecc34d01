"""The gateway's own checks and the device's words, shared by jobs and the jog.

:func:`check_segments` checks every segment again here, with the device's
own numbers in its own float32 arithmetic (envelope, the patient's range
and speed, continuity, duration), so a segment the device would refuse is
refused before motion starts — and the device checks once more.
:func:`make_configure` builds the sealed ``configure`` for a patient;
:func:`describe_rejection` says in a sentence why the device refused a
command.
"""

from __future__ import annotations

import math
import struct

from rehap_routines import ENVELOPE, Limits, Pose, Segment

from ..protocol import CommandRejected, Configure, Controller, MessageType, RejectReason, seal_configure
from .model import PatientSettings

__all__ = ["check_envelope", "check_segments", "describe_rejection", "make_configure"]

MAX_SEGMENT_MS = 600_000  # the device's own bound (core/device README)
CONTINUITY_DEG = 0.05  # the device's continuity tolerance
PEAK_SPEED_FACTOR_F32 = 2.6018242  # control::kPeakSpeedFactor, as the device has it


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def check_segments(segments: tuple[Segment, ...] | list[Segment], limits: Limits, start: Pose) -> list[str]:
    """Every reason the device would refuse one of ``segments`` (empty if
    none), computed as the device computes it: the envelope, the patient's
    range, continuity within 0.05° from ``start``, the duration, and the peak
    speed in float32. The routine compiler checked the same in double; this
    is the gateway's own layer (DESIGN §9)."""
    problems: list[str] = []
    previous = {"femur": start.femur_deg, "tibia": start.tibia_deg}
    factor = _f32(PEAK_SPEED_FACTOR_F32)
    for segment in segments:
        where = f"segment {segment.index + 1} (line {segment.line})"
        if not 0 < segment.duration_ms <= MAX_SEGMENT_MS:
            problems.append(f"{where}: duration {segment.duration_ms} ms outside 1..{MAX_SEGMENT_MS}")
        duration_s = _f32(_f32(float(segment.duration_ms)) * _f32(0.001))
        for link in ("femur", "tibia"):
            a = _f32(getattr(segment, f"{link}_start_deg"))
            b = _f32(getattr(segment, f"{link}_end_deg"))
            hard, mine = ENVELOPE.link(link), limits.link(link)
            if not (math.isfinite(a) and math.isfinite(b)):
                problems.append(f"{where}: {link} angle not finite")
                continue
            if not abs(_f32(a - _f32(previous[link]))) <= CONTINUITY_DEG:
                problems.append(f"{where}: {link} starts at {a:.3f} deg, not where the previous move ended ({previous[link]:.3f})")
            for angle in (a, b):
                if not hard.min_deg <= angle <= hard.max_deg:
                    problems.append(f"{where}: {link} {angle:g} deg outside the device envelope {hard.range_text()}")
                elif not _f32(mine.min_deg) <= angle <= _f32(mine.max_deg):
                    problems.append(f"{where}: {link} {angle:g} deg outside the limits {mine.range_text()}")
            if duration_s > 0:
                peak = _f32(_f32(factor * abs(_f32(b - a))) / duration_s)
                limit = _f32(min(mine.max_speed_deg_s, hard.max_speed_deg_s))
                if peak > limit:
                    problems.append(f"{where}: {link} peaks at {peak:.3f} deg/s, above the limit {limit:g} deg/s")
            previous[link] = b
        if len(problems) > 20:
            problems.append("...")
            break
    return problems


def check_envelope(femur_deg: float, tibia_deg: float) -> list[str]:
    """Why these angles are not a pose of the machine (empty if they are):
    each must be a number inside the hard envelope, as the device has it in
    float32 (``set_position``'s own check)."""
    problems = []
    for link, value in (("femur", femur_deg), ("tibia", tibia_deg)):
        hard = ENVELOPE.link(link)
        if not math.isfinite(value):
            problems.append(f"{link} {value} is not an angle")
        elif not hard.min_deg <= _f32(value) <= hard.max_deg:
            problems.append(f"{link} {value:g} deg is outside the device envelope {hard.range_text()}")
    return problems


def make_configure(limits: Limits, patient: PatientSettings) -> Configure:
    return seal_configure(Configure(
        femur_min_deg=limits.femur.min_deg, femur_max_deg=limits.femur.max_deg,
        femur_max_speed_deg_s=limits.femur.max_speed_deg_s,
        tibia_min_deg=limits.tibia.min_deg, tibia_max_deg=limits.tibia.max_deg,
        tibia_max_speed_deg_s=limits.tibia.max_speed_deg_s,
        controller=Controller(patient.controller),
        patient_height_m=patient.height_m, patient_weight_kg=patient.weight_kg,
        resistance_sensitivity=patient.resistance_sensitivity, config_crc=0,
    ))


_REFUSAL_DETAIL = {1: "wrong state", 2: "not configured", 3: "the cause persists", 4: "outside limits", 5: "busy (still stopping or backing off)"}
POSITION_UNKNOWN_HINT = ("the joint angles are not known (lost at an encoder fault or a reset): "
                         "confirm the leg's pose with set_position first")


def describe_rejection(event: CommandRejected) -> str:
    try:
        kind = MessageType(event.rejected_type).name.lower()
    except ValueError:
        kind = f"0x{event.rejected_type:02x}"
    reason = RejectReason(event.reason).name.lower() if event.reason in RejectReason._value2member_map_ else str(event.reason)
    text = f"the device refused {kind}: {reason}"
    if event.reason == RejectReason.POSITION_UNKNOWN:
        text += f" ({POSITION_UNKNOWN_HINT})"
    elif event.rejected_type == MessageType.SET_POSITION and event.reason == RejectReason.OUT_OF_LIMITS:
        text += f" ({('femur', 'tibia')[event.detail] if event.detail in (0, 1) else event.detail} outside the envelope)"
    elif event.rejected_type != MessageType.QUEUE_SEGMENT and event.detail in _REFUSAL_DETAIL:
        text += f" ({_REFUSAL_DETAIL[event.detail]})"
    elif event.detail:
        text += f" (detail {event.detail})"
    return text
