// The smooth point-to-point trajectory of the paper (eq. 3), in float.
//
// With s = (t - T1) / (T2 - T1) clamped to [0, 1]:
//
//   r(t) = (rf - p) * s^5 * (252 - 1050 s + 1800 s^2 - 1575 s^3 + 700 s^4
//                            - 126 s^5) + p
//
// This is the regularised incomplete beta function I_s(5, 6), a degree-10
// Bezier curve with control points p x5 then rf x6: its first four
// derivatives vanish at both ends, it is monotonic, and it is asymmetric
// (s = 0.5 gives 0.623046875 of the move). The Python twin is
// routines/src/rehap_routines/trajectory.py; both must pass
// routines/vectors/trajectory.json, computed in rational arithmetic.
//
// Float evaluation: the same polynomial, term for term, but its inner factor
// is evaluated in u = 1 - s, where it reads
//
//   252 - 1050 s + 1800 s^2 - 1575 s^3 + 700 s^4 - 126 s^5
//     = 1 + 5 u + 15 u^2 + 35 u^3 + 70 u^4 + 126 u^5      (u = 1 - s)
//
// (the coefficients are C(4+k, 4); expanding either side gives the other
// with exact integers, and tests/test_trajectory.cpp checks it). Every term
// is positive, so the float result is good to a few ulp over all of [0, 1].
// Evaluated as written instead, the partial sums reach ~1000 while the sum
// is ~1 near s = 1: float rounding then overshoots the target by up to
// 1.15e-4 of the move (0.016 deg on a 140 deg move) and wobbles there, a
// reference that is non-monotonic and leaves the envelope. position_deg()
// still returns end_deg exactly once t >= duration.
//
// No double anywhere: every literal is a float (the Cortex-M3 has no FPU and
// double soft-float is several times dearer than float).
#pragma once

namespace rehap::control {

// Fraction of the move done at normalised time s; 0 for s <= 0 (and NaN),
// exactly 1 for s >= 1.
float trajectory_shape(float s);

// d shape / ds = 1260 s^4 (1-s)^5; 0 outside (0, 1).
float trajectory_shape_rate(float s);

// Shape and d shape / ds together, for s strictly inside (0, 1) (callers
// guard the ends): the one float evaluation of eq. 3 that Move and the
// device's motion executor share, so they agree to the bit.
struct ShapePoint {
  float shape;
  float rate;
};
ShapePoint trajectory_shape_point(float s);

// d^2 shape / ds^2 = 1260 s^3 (1-s)^4 (4 - 9 s); 0 outside (0, 1).
float trajectory_shape_rate2(float s);

// Where the speed peaks and its factor: peak |v| = factor * |delta| / T.
constexpr float kPeakSpeedS = 4.0f / 9.0f;
constexpr float kPeakSpeedFactor = 2.6018242f;  // 1260 (4/9)^4 (5/9)^5

// Peak acceleration is at s = (8 - sqrt 10) / 18 (the smaller root of
// 18 s^2 - 16 s + 3 = 0): peak |a| = factor * |delta| / T^2. The peak
// deceleration, at s = (8 + sqrt 10) / 18, is smaller: the curve is
// asymmetric. Values computed to 40 digits and rounded to float.
constexpr float kPeakAccelerationS = 0.26876235f;
constexpr float kPeakAccelerationFactor = 11.058087f;
constexpr float kPeakDecelerationS = 0.62012654f;
constexpr float kPeakDecelerationFactor = 9.8932122f;

// Position, velocity and acceleration at one instant.
struct MoveSample {
  float position_deg;
  float velocity_deg_s;
  float acceleration_deg_s2;
};

// One move of one link: from start_deg to end_deg in duration_s, with
// t_s counted from the start of the move. A move with duration_s <= 0 is
// already finished: it sits at end_deg with zero velocity.
struct Move {
  float start_deg;
  float end_deg;
  float duration_s;

  float position_deg(float t_s) const;
  float velocity_deg_s(float t_s) const;
  float acceleration_deg_s2(float t_s) const;

  // All three at once, for the control loop: one divide instead of five
  // and the powers of s and 1 - s shared (on the M3 without FPU this costs
  // about as much as position_deg() alone). Same values as the three calls.
  MoveSample sample(float t_s) const;

  // Largest |velocity| and |acceleration| along the move; used to check
  // a move against the speed limits before it starts.
  float peak_speed_deg_s() const;
  float peak_acceleration_deg_s2() const;
};

// Shortest duration whose peak speed stays within max_speed_deg_s.
float shortest_duration_s(float delta_deg, float max_speed_deg_s);

}  // namespace rehap::control
