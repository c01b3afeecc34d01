// Paper eq. 3; see trajectory.hpp.
#include "control/trajectory.hpp"

#include "control/units.hpp"

namespace rehap::control {

namespace {

// Guards written as "not positive" so that a NaN time gives the start.
inline bool inside_unit(float s) { return is_positive(s) && lt_f(s, 1.0f); }

}  // namespace

ShapePoint trajectory_shape_point(float s) {
  const float u = 1.0f - s;
  const float s2 = s * s;
  const float s3 = s2 * s;
  const float u2 = u * u;
  const float u4 = u2 * u2;
  // 252 - 1050 s + 1800 s^2 - 1575 s^3 + 700 s^4 - 126 s^5, rewritten in
  // u = 1 - s where every term is positive (see the header): no cancellation.
  const float inner = 1.0f + u * (5.0f + u * (15.0f + u * (35.0f + u * (70.0f + u * 126.0f))));
  // s^5 rounds down while the inner factor rounds up: their product can land
  // one ulp above 1 just before the end. The reference never overshoots.
  return {min_f(s3 * s2 * inner, 1.0f), 1260.0f * (s3 * s) * (u4 * u)};
}

float trajectory_shape(float s) {
  if (!is_positive(s)) return 0.0f;
  if (ge_f(s, 1.0f)) return 1.0f;
  return trajectory_shape_point(s).shape;
}

float trajectory_shape_rate(float s) {
  if (!inside_unit(s)) return 0.0f;
  const float u = 1.0f - s;
  const float s2 = s * s;
  const float u2 = u * u;
  return 1260.0f * (s2 * s2) * (u2 * u2 * u);
}

float trajectory_shape_rate2(float s) {
  if (!inside_unit(s)) return 0.0f;
  const float u = 1.0f - s;
  const float u2 = u * u;
  return 1260.0f * (s * s * s) * (u2 * u2) * (4.0f - 9.0f * s);
}

float Move::position_deg(float t_s) const {
  // Exact at the end, whatever rounding the polynomial has.
  if (!is_positive(duration_s) || ge_f(t_s, duration_s)) return end_deg;
  return (end_deg - start_deg) * trajectory_shape(t_s / duration_s) + start_deg;
}

float Move::velocity_deg_s(float t_s) const {
  if (!is_positive(duration_s)) return 0.0f;
  return (end_deg - start_deg) * trajectory_shape_rate(t_s / duration_s) / duration_s;
}

float Move::acceleration_deg_s2(float t_s) const {
  if (!is_positive(duration_s)) return 0.0f;
  return (end_deg - start_deg) * trajectory_shape_rate2(t_s / duration_s) /
         (duration_s * duration_s);
}

MoveSample Move::sample(float t_s) const {
  if (!is_positive(duration_s) || ge_f(t_s, duration_s)) return {end_deg, 0.0f, 0.0f};
  const float inv_duration = 1.0f / duration_s;
  const float s = t_s * inv_duration;
  if (!is_positive(s)) return {start_deg, 0.0f, 0.0f};
  const float delta = end_deg - start_deg;
  const ShapePoint point = trajectory_shape_point(s);
  const float delta_per_s = delta * inv_duration;
  return {delta * point.shape + start_deg, delta_per_s * point.rate,
          delta_per_s * inv_duration * trajectory_shape_rate2(s)};
}

float Move::peak_speed_deg_s() const {
  if (!is_positive(duration_s)) return 0.0f;
  return kPeakSpeedFactor * abs_f(end_deg - start_deg) / duration_s;
}

float Move::peak_acceleration_deg_s2() const {
  if (!is_positive(duration_s)) return 0.0f;
  return kPeakAccelerationFactor * abs_f(end_deg - start_deg) / (duration_s * duration_s);
}

float shortest_duration_s(float delta_deg, float max_speed_deg_s) {
  if (!is_positive(max_speed_deg_s)) return 0.0f;
  return kPeakSpeedFactor * abs_f(delta_deg) / max_speed_deg_s;
}

}  // namespace rehap::control
