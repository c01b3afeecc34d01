"""Can the device move this patient's leg? Link lengths and gravity torque.

The paper's link lengths (eq. 1, 2): femur 0.245 H, tibia 0.285 H, clamped
to the links' adjustable 0.3–0.5 m. The gravity model is the firmware's
(``device/core/control/leg_model.hpp``, ``from_patient``): thigh 10.3 % and
shank + foot 5.8 % of body mass, centres at 0.433 of the femur and 0.606 of
Winter's 0.246 H knee–ankle segment, plus the machine's own moving masses.
With f = femur (hip flexion from level) and t = tibia (knee flexion):

    femur:  g [ (m_t c_t + m_s L_f) cos f + m_s c_s cos(f − t) ]
    tibia:  g m_s c_s |cos(f − t)|

The actuators give 144 N m at the hip (wiper motor through the 1:8 chain)
and 18 N m at the knee. A patient is accepted only with limits whose worst
case over the whole range box stays inside both; otherwise the request is
refused with the torque, where it peaks, and what would fit.

The paper designed for 1.5–1.8 m and at most 80 kg: patients outside that
are accepted when the torque check passes, with a warning saying so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

from rehap_routines.limits import Limits

__all__ = ["CAPACITY_NM", "Capacity", "assess", "link_lengths"]

G = 9.81
MIN_LINK_M, MAX_LINK_M = 0.3, 0.5
CAPACITY_NM = {"femur": 144.0, "tibia": 18.0}
DESIGN_HEIGHT_M = (1.5, 1.8)
DESIGN_MAX_WEIGHT_KG = 80.0
# The machine's moving masses: the same numbers as leg_model.hpp and rehap-sim's plant.
FEMUR_LINK_KG, TIBIA_LINK_KG, TIBIA_MOTOR_KG = 1.5, 1.0, 1.6
SHANK_SEGMENT_FRACTION = 0.246


def _clamp(value: float) -> float:
    return min(max(value, MIN_LINK_M), MAX_LINK_M)


def link_lengths(height_m: float) -> dict[str, float]:
    return {"femur": _clamp(0.245 * height_m), "tibia": _clamp(0.285 * height_m)}


@dataclass(frozen=True)
class _Leg:
    femur_m: float
    thigh_kg: float
    thigh_com_m: float
    shank_kg: float
    shank_com_m: float

    @classmethod
    def on_machine(cls, height_m: float, weight_kg: float) -> "_Leg":
        lengths = link_lengths(height_m)
        femur = lengths["femur"]
        thigh_kg, thigh_moment = 0.103 * weight_kg, 0.103 * weight_kg * 0.433 * femur
        thigh_moment += FEMUR_LINK_KG * 0.5 * femur + TIBIA_MOTOR_KG * femur
        thigh_kg += FEMUR_LINK_KG + TIBIA_MOTOR_KG
        shank_kg = 0.058 * weight_kg
        shank_moment = shank_kg * 0.606 * SHANK_SEGMENT_FRACTION * height_m + TIBIA_LINK_KG * 0.5 * lengths["tibia"]
        shank_kg += TIBIA_LINK_KG
        return cls(femur, thigh_kg, thigh_moment / thigh_kg, shank_kg, shank_moment / shank_kg)

    def torque_nm(self, link: str, femur_deg: float, tibia_deg: float) -> float:
        shank = G * self.shank_kg * self.shank_com_m * math.cos(math.radians(femur_deg - tibia_deg))
        if link == "tibia":
            return abs(shank)
        thigh = G * (self.thigh_kg * self.thigh_com_m + self.shank_kg * self.femur_m) * math.cos(math.radians(femur_deg))
        return abs(thigh + shank)


def _worst(leg: _Leg, link: str, limits: Limits) -> tuple[float, float, float]:
    """(torque, femur_deg, tibia_deg) of the largest holding torque over the range box.

    Both torques are sums of cosines of f and f − t, so their extremes lie on
    the box's corners or where f or f − t is a multiple of 180°; a 1° grid
    with those lines added finds them exactly."""
    f_lo, f_hi = limits.femur.min_deg, limits.femur.max_deg
    t_lo, t_hi = limits.tibia.min_deg, limits.tibia.max_deg

    def grid(lo: float, hi: float, extra: list[float]) -> list[float]:
        points = {lo, hi, *[v for v in extra if lo <= v <= hi]}
        points.update(float(x) for x in range(math.ceil(lo), math.floor(hi) + 1))
        return sorted(points)

    best = (-1.0, 0.0, 0.0)
    for f in grid(f_lo, f_hi, [0.0]):
        for t in grid(t_lo, t_hi, [f - 180.0, f, f + 180.0]):
            torque = leg.torque_nm(link, f, t)
            if torque > best[0]:
                best = (torque, f, t)
    return best


def _what_fits(leg: _Leg, link: str) -> str:
    if link == "tibia":
        level_nm = G * leg.shank_kg * leg.shank_com_m
        margin = math.degrees(math.acos(CAPACITY_NM["tibia"] / level_nm))
        return (f"the shank must stay at least {margin:.1f} deg from level: e.g. tibia min_deg at least "
                f"femur max_deg + {margin:.1f}")
    return "narrow the femur range away from level (0 deg), where the hip carries the whole leg"


@dataclass(frozen=True)
class Capacity:
    link_lengths_m: dict[str, float]
    peak_torque_nm: dict[str, float]  # worst case over the range box
    capacity_nm: dict[str, float]
    problems: list[str]  # why the device cannot (empty = it can)
    warnings: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {
            "link_lengths_m": {k: round(v, 4) for k, v in self.link_lengths_m.items()},
            "peak_gravity_torque_nm": {k: round(v, 2) for k, v in self.peak_torque_nm.items()},
            "capacity_nm": dict(self.capacity_nm),
            "warnings": list(self.warnings),
        }


@lru_cache(maxsize=4096)  # a pure function of its arguments (Limits is frozen): every patient list asks it again
def assess(height_m: float, weight_kg: float, limits: Limits) -> Capacity:
    leg = _Leg.on_machine(height_m, weight_kg)
    peaks: dict[str, float] = {}
    problems: list[str] = []
    for link in ("femur", "tibia"):
        torque, f, t = _worst(leg, link, limits)
        peaks[link] = torque
        if torque > CAPACITY_NM[link]:
            joint = "hip" if link == "femur" else "knee"
            problems.append(
                f"the {joint} would have to hold {torque:.1f} N m at femur {f:g} deg, tibia {t:g} deg, "
                f"more than its actuator's {CAPACITY_NM[link]:g} N m; " + _what_fits(leg, link)
            )
    warnings = []
    lo, hi = DESIGN_HEIGHT_M
    if not lo <= height_m <= hi:
        warnings.append(f"height {height_m:g} m is outside the paper's design range {lo:g}-{hi:g} m")
    if weight_kg > DESIGN_MAX_WEIGHT_KG:
        warnings.append(f"weight {weight_kg:g} kg is above the paper's design maximum {DESIGN_MAX_WEIGHT_KG:g} kg")
    lengths = link_lengths(height_m)
    for link, factor in (("femur", 0.245), ("tibia", 0.285)):
        if lengths[link] != factor * height_m:
            warnings.append(f"the {link} link is set to {lengths[link]:g} m, the nearest the device allows to "
                            f"{factor * height_m:.3f} m")
    return Capacity(lengths, peaks, dict(CAPACITY_NM), problems, warnings)
