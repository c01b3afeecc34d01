"""Teach mode's arithmetic, free of viser: joint angles <-> rotations, the
limits enforced while dragging, and the ``t`` line a taught position becomes.

Conventions (device/core/control/leg_model.hpp, routines/LANGUAGE.md): the
patient lies supine on the bed, the hip at the origin, +x along the bed
towards the feet, +z up. The femur angle ``a`` is hip flexion from level
(the thigh points along (cos a, 0, sin a)); the tibia angle ``b`` is knee
flexion from the thigh's line, so the shank's elevation is ``a - b``. Both
joints turn about the y axis: the hip's frame is R_y(-a), the knee's frame
relative to the thigh is R_y(+b).

A taught position is written as ``t<D>a<A>b<B>`` with D the shortest
duration whose peak speed (rehap_routines.trajectory, the firmware's math)
stays within the patient's speed limit for both links, rounded up to the
language's millisecond, from the position the previous line ended at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal

from rehap_routines import LINKS, Limits, Pose
from rehap_routines import trajectory

__all__ = [
    "ANGLE_DECIMALS", "TaughtLine", "angle_from_wxyz", "clamp_angle", "clamp_pose", "format_number",
    "knee_and_ankle", "quantize_angle", "teach_line", "wxyz_for",
]

#: Angles taught by dragging are written to a tenth of a degree (the device
#: does not place a limb closer than that; the language would allow 0.001).
ANGLE_DECIMALS = 1


def wrap_deg(angle: float) -> float:
    """The same angle in (-180, 180]."""
    wrapped = math.fmod(angle + 180.0, 360.0)
    if wrapped <= 0.0:
        wrapped += 360.0
    return wrapped - 180.0


def clamp_angle(angle_deg: float, lo: float, hi: float, previous: float | None = None) -> float:
    """``angle_deg`` (any turn) inside [lo, hi].

    With ``previous`` (where the joint is now, inside the range) the angle is
    first taken as the turn nearest to it, so a ring dragged on past a limit
    stays at that limit however far it goes (up to half a turn away), rather
    than jumping to the other end. Without it, an angle outside the range
    goes to the limit nearer around the circle."""
    if not math.isfinite(angle_deg):
        return previous if previous is not None and lo <= previous <= hi else lo
    if previous is not None and math.isfinite(previous):
        unwrapped = previous + wrap_deg(angle_deg - previous)
        return min(max(unwrapped, lo), hi)
    a = wrap_deg(angle_deg)
    for candidate in (a, a + 360.0, a - 360.0):
        if lo <= candidate <= hi:
            return candidate
    to_lo = abs(wrap_deg(a - lo))
    to_hi = abs(wrap_deg(a - hi))
    return lo if to_lo <= to_hi else hi


def quantize_angle(angle_deg: float, lo: float, hi: float, decimals: int = ANGLE_DECIMALS) -> float:
    """``angle_deg`` (inside [lo, hi]) rounded to ``decimals``, never leaving [lo, hi]."""
    step = Decimal(1).scaleb(-decimals)
    value = Decimal(repr(angle_deg)).quantize(step)
    if value < Decimal(repr(lo)):
        value = Decimal(repr(lo)).quantize(step, rounding=ROUND_CEILING)
    if value > Decimal(repr(hi)):
        value = Decimal(repr(hi)).quantize(step, rounding=ROUND_FLOOR)
    result = float(value)
    return 0.0 if result == 0.0 else result  # no "-0"


def clamp_pose(femur_deg: float, tibia_deg: float, limits: Limits, previous: Pose | None = None) -> Pose:
    """Both angles inside the patient's range, quantized as they will be written
    (``previous``: where the leg is now, for a drag's continuity; see clamp_angle)."""
    angles = []
    for link, angle in (("femur", femur_deg), ("tibia", tibia_deg)):
        mine = limits.link(link)
        before = previous.of(link) if previous is not None and mine.contains(previous.of(link)) else None
        angles.append(quantize_angle(clamp_angle(angle, mine.min_deg, mine.max_deg, before), mine.min_deg, mine.max_deg))
    return Pose(*angles)


def _rot_y(theta_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(theta_rad / 2.0), 0.0, math.sin(theta_rad / 2.0), 0.0)


def wxyz_for(link: str, angle_deg: float) -> tuple[float, float, float, float]:
    """The joint frame's rotation (w, x, y, z) for a link's angle: the hip's
    relative to the bed, the knee's relative to the thigh."""
    sign = -1.0 if link == "femur" else 1.0
    return _rot_y(sign * math.radians(angle_deg))


def angle_from_wxyz(link: str, wxyz: tuple[float, float, float, float] | list[float]) -> float:
    """The link's angle (degrees, in (-180, 180]) of a joint frame's rotation:
    where the rotation sends the link's own axis (+x), projected on the
    joint's plane (x-z), so a gizmo's small off-axis drift is ignored."""
    w, x, y, z = (float(v) for v in wxyz)
    norm = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    vx = 1.0 - 2.0 * (y * y + z * z)  # first column of the rotation matrix
    vz = 2.0 * (x * z - w * y)
    elevation = math.degrees(math.atan2(vz, vx))
    return elevation if link == "femur" else -elevation


def knee_and_ankle(pose: Pose, femur_m: float, tibia_m: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Where the knee and the end of the tibia link are (x, y, z), hip at the origin."""
    f = math.radians(pose.femur_deg)
    s = math.radians(pose.femur_deg - pose.tibia_deg)
    knee = (femur_m * math.cos(f), 0.0, femur_m * math.sin(f))
    return knee, (knee[0] + tibia_m * math.cos(s), 0.0, knee[2] + tibia_m * math.sin(s))


def format_number(value: float | Decimal, decimals: int = 3) -> str:
    """A number as the language writes it canonically: no sign on 0, no trailing zeros."""
    text = f"{Decimal(repr(float(value))).quantize(Decimal(1).scaleb(-decimals)):f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


@dataclass(frozen=True)
class TaughtLine:
    text: str  # e.g. "t5.204a30b60"
    duration_s: float
    pose: Pose


def shortest_duration_ms(start: Pose, end: Pose, limits: Limits) -> int:
    """The shortest whole number of milliseconds in which a ``t`` move start -> end
    keeps both links' peak speed within the limits (0 if nothing moves)."""
    seconds = max(
        trajectory.shortest_duration(end.of(link) - start.of(link), limits.link(link).max_speed_deg_s)
        for link in LINKS
    )
    return math.ceil(seconds * 1000.0 - 1e-9) if seconds > 0 else 0


def teach_line(start: Pose, end: Pose, limits: Limits) -> TaughtLine:
    """The ``t`` line moving the leg from ``start`` to ``end`` (already clamped)
    as fast as the patient's speed limits allow. ValueError if nothing moves."""
    duration_ms = shortest_duration_ms(start, end, limits)
    if duration_ms == 0:
        raise ValueError("the leg is where the previous position left it: there is no move to add")
    duration_s = duration_ms / 1000.0
    text = f"t{format_number(duration_s)}a{format_number(end.femur_deg)}b{format_number(end.tibia_deg)}"
    return TaughtLine(text, duration_s, end)
