"""The smooth point-to-point trajectory of the paper (eq. 3), in one place.

With s = (t - T1) / (T2 - T1) clamped to [0, 1]:

    r(t) = (rf - p) * s^5 * (r1 - r2 s + r3 s^2 - r4 s^3 + r5 s^4 - r6 s^5) + p

with r1..r6 = 252, 1050, 1800, 1575, 700, 126. This is the regularised
incomplete beta function I_s(5, 6): derivatives 1-4 vanish at both ends, the
curve is monotonic, and its shape factor has the closed-form derivatives

    ds-rate:  1260 s^4 (1-s)^5
    ds2-rate: 1260 s^3 (1-s)^4 (4 - 9 s)

The firmware (device/core/control/trajectory.hpp) evaluates the same
function in float; both must pass routines/vectors/trajectory.json, which
is computed exactly in rational arithmetic.
"""

from __future__ import annotations

import math

R1, R2, R3, R4, R5, R6 = 252.0, 1050.0, 1800.0, 1575.0, 700.0, 126.0

#: Where the speed peaks (s = 4/9) and its factor: peak speed = factor * |delta| / T.
PEAK_SPEED_S = 4.0 / 9.0
PEAK_SPEED_FACTOR = 1260.0 * PEAK_SPEED_S**4 * (1.0 - PEAK_SPEED_S) ** 5  # 2.6018...

#: Where the acceleration peaks: the smaller root of 18 s^2 - 16 s + 3 = 0.
PEAK_ACCELERATION_S = (8.0 - math.sqrt(10.0)) / 18.0
PEAK_ACCELERATION_FACTOR = (
    1260.0
    * PEAK_ACCELERATION_S**3
    * (1.0 - PEAK_ACCELERATION_S) ** 4
    * (4.0 - 9.0 * PEAK_ACCELERATION_S)
)  # 11.058...


def clamp_unit(s: float) -> float:
    return 0.0 if s <= 0.0 else 1.0 if s >= 1.0 else s


def shape(s: float) -> float:
    """Fraction of the move done at normalised time s (0 at s<=0, 1 at s>=1)."""
    s = clamp_unit(s)
    return s**5 * (R1 - R2 * s + R3 * s**2 - R4 * s**3 + R5 * s**4 - R6 * s**5)


def shape_rate(s: float) -> float:
    """d shape / ds."""
    if s <= 0.0 or s >= 1.0:
        return 0.0
    return 1260.0 * s**4 * (1.0 - s) ** 5


def shape_rate2(s: float) -> float:
    """d^2 shape / ds^2."""
    if s <= 0.0 or s >= 1.0:
        return 0.0
    return 1260.0 * s**3 * (1.0 - s) ** 4 * (4.0 - 9.0 * s)


def position(start: float, end: float, duration_s: float, t_s: float) -> float:
    """Angle at time t_s (seconds since the move began) of a move start -> end."""
    if t_s >= duration_s:
        return end  # exact at the end, whatever rounding the polynomial has
    angle = (end - start) * shape(t_s / duration_s) + start
    return min(max(angle, min(start, end)), max(start, end))  # rounding never overshoots


def velocity(start: float, end: float, duration_s: float, t_s: float) -> float:
    return (end - start) * shape_rate(t_s / duration_s) / duration_s


def acceleration(start: float, end: float, duration_s: float, t_s: float) -> float:
    return (end - start) * shape_rate2(t_s / duration_s) / duration_s**2


def peak_speed(delta: float, duration_s: float) -> float:
    """Largest |velocity| of a move of `delta` in `duration_s`."""
    return PEAK_SPEED_FACTOR * abs(delta) / duration_s


def shortest_duration(delta: float, max_speed: float) -> float:
    """Shortest duration whose peak speed stays within max_speed."""
    return PEAK_SPEED_FACTOR * abs(delta) / max_speed
