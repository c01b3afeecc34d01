"""Can the plant follow a test at all? Computed from the plant's parameters.

For each link whose reference moves, along the compiled trajectory (every
5 ms): the torque the joint must deliver to follow the reference
(quasi-static: gravity holding torque + the joint's Coulomb and viscous
friction; the rotor's reflected inertia J N^2 times the reference's
acceleration is added on the motor side; the leg's own inertial torque,
<= 0.2 N m at these speeds, is left out) against what the motor gives at
full duty *at that speed* (Kt (V - Ke N w) / R, less the brushes' and the
rotor's friction, through the gear's efficiency, less the joint's friction).
Where the load overhauls the gear (lowering) the motor still has to push,
by the worm's reverse efficiency (plant/README.md, "Gears").

A run is impossible when, anywhere along the moving reference, the joint
needs more than full supply voltage: the reason names the link, the time,
the pose, the torque needed and the torque the motor gives there.

The leg and drive-train equations are the plant's (device/sim/plant/README.md),
fed with the plant file's numbers; with the defaults they reproduce that
README's table: stall torque 116.5 N m (femur) / 16.0 N m (tibia), holding
torque 64.7 / 14.7 N m for 1.80 m / 80 kg with the leg level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rehap_routines.trajectory import acceleration, position, velocity

STEP_S = 0.005


@dataclass(frozen=True)
class Leg:
    l1: float      # femur link, m
    m1c1: float    # body 1 (thigh + femur link + tibia motor): mass x centre, kg m
    m2: float      # body 2 (shank + foot + tibia link), kg
    m2c2: float

    @staticmethod
    def of(p: dict, height_m: float, weight_kg: float) -> "Leg":
        def link(fraction: float) -> float:
            return min(max(fraction * height_m, p["link_min_length_m"]), p["link_max_length_m"])

        l1, l2 = link(p["femur_length_fraction"]), link(p["tibia_length_fraction"])
        thigh = p["thigh_mass_fraction"] * weight_kg
        shank = p["shank_mass_fraction"] * weight_kg
        m1c1 = (thigh * p["thigh_com_fraction"] * l1 + p["femur_link_mass_kg"] * p["femur_link_com_fraction"] * l1
                + p["tibia_motor_mass_kg"] * l1)
        m2 = shank + p["tibia_link_mass_kg"]
        m2c2 = (shank * p["shank_com_fraction"] * p["shank_length_fraction"] * height_m
                + p["tibia_link_mass_kg"] * p["tibia_link_com_fraction"] * l2)
        return Leg(l1, m1c1, m2, m2c2)

    def holding_nm(self, g: float, a_deg: float, b_deg: float) -> tuple[float, float]:
        """The torque each joint must supply to hold the leg (femur, tibia)."""
        a, s = math.radians(a_deg), math.radians(a_deg - b_deg)
        return (g * ((self.m1c1 + self.m2 * self.l1) * math.cos(a) + self.m2c2 * math.cos(s)),
                -g * self.m2c2 * math.cos(s))


@dataclass(frozen=True)
class Drive:
    """One joint's drive train at full supply."""
    ratio: float
    efficiency: float      # driving
    reverse: float         # overhauling: the motor pushes reverse x load (the worm's 2 - 1/eta, x chain)
    coulomb_nm: float      # joint
    viscous_nm_s: float
    p: dict

    @staticmethod
    def of(p: dict, link: str) -> "Drive":
        chain_r, chain_e = (p["femur_chain_ratio"], p["femur_chain_efficiency"]) if link == "a" else (1.0, 1.0)
        prefix = "femur" if link == "a" else "tibia"
        return Drive(p["worm_gear_ratio"] * chain_r, p["worm_efficiency"] * chain_e,
                     -(2.0 - 1.0 / p["worm_efficiency"]) * chain_e,
                     p[f"{prefix}_coulomb_friction_nm"], p[f"{prefix}_viscous_friction_nm_s_rad"], p)

    def budget(self, holding_nm: float, speed_rad_s: float, accel_rad_s2: float) -> tuple[float, float, float]:
        """(joint torque needed along the motion, joint torque full duty gives, supply fraction needed)."""
        p = self.p
        direction = 1.0 if speed_rad_s >= 0 else -1.0
        w = abs(speed_rad_s)
        w_m = w * self.ratio
        need_joint = holding_nm * direction + self.coulomb_nm + self.viscous_nm_s * w  # resists the motion if > 0
        motor_losses = (p["motor_coulomb_friction_nm"] + p["motor_viscous_friction_nm_s_rad"] * w_m
                        + p["motor_rotor_inertia_kg_m2"] * self.ratio * accel_rad_s2 * direction)
        if need_joint >= 0:
            shaft = need_joint / (self.ratio * self.efficiency)
        else:  # overhauled: the worm's friction still has to be driven
            shaft = -need_joint * -self.reverse / self.ratio
        current = (shaft + motor_losses) / p["motor_torque_constant_nm_a"]
        volts = p["motor_resistance_ohm"] * current + p["motor_back_emf_v_s_rad"] * w_m
        supply = p["supply_voltage_v"]
        full_current = (supply - p["motor_back_emf_v_s_rad"] * w_m) / p["motor_resistance_ohm"]
        full_shaft = full_current * p["motor_torque_constant_nm_a"] - motor_losses
        gives = full_shaft * self.ratio * self.efficiency - self.coulomb_nm - self.viscous_nm_s * w
        needs = holding_nm * direction
        return needs, gives, volts / supply


def check(p: dict, segments: list[dict], height_m: float, weight_kg: float) -> list[str]:
    """Why the plant cannot follow these segments (empty: it can), one line per link."""
    leg = Leg.of(p, height_m, weight_kg)
    drives = {"a": Drive.of(p, "a"), "b": Drive.of(p, "b")}
    worst: dict[str, tuple] = {}
    t0 = 0.0
    for seg in segments:
        T = seg["duration_ms"] / 1000.0
        ends = {"a": (seg["femur_start_deg"], seg["femur_end_deg"]), "b": (seg["tibia_start_deg"], seg["tibia_end_deg"])}
        steps = max(1, int(T / STEP_S))
        for k in range(1, steps):
            t = k * T / steps
            a = position(*ends["a"], T, t)
            b = position(*ends["b"], T, t)
            hold = dict(zip("ab", leg.holding_nm(p["gravity_m_s2"], a, b)))
            for link, (start, end) in ends.items():
                if start == end:
                    continue  # held by the worm: no motor torque needed
                v = math.radians(velocity(start, end, T, t))
                acc = math.radians(acceleration(start, end, T, t))
                needs, gives, supply = drives[link].budget(hold[link], v, acc)
                if supply > 1.0 and (link not in worst or supply > worst[link][0]):
                    worst[link] = (supply, t0 + t, a, b, needs, gives, math.degrees(abs(v)))
        t0 += T
    reasons = []
    for link, (supply, t, a, b, needs, gives, v) in sorted(worst.items()):
        name = "femur" if link == "a" else "tibia"
        reasons.append(f"{name} at {t:.1f} s (a {a:.0f}, b {b:.0f} deg, {v:.1f} deg/s): needs {needs:.1f} N m "
                       f"against gravity, motor gives {gives:.1f} N m at full duty ({supply * 100:.0f} % of the supply)")
    return reasons


def stall_torque_nm(p: dict, link: str) -> float:
    """The joint's torque at full duty and zero speed, after its friction (plant/README.md's table)."""
    return Drive.of(p, link).budget(0.0, 0.0, 0.0)[1]
