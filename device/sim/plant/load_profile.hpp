// A patient who does not stay passive: an extra torque at a joint, as a
// function of the plant's time, for the firmware's resistance and stall
// detectors.
//
// Two kinds, because a real patient does both:
//   kFixed   the profile's value is a signed joint torque, N m, positive in
//            the direction that raises the angle (a spasm that pulls the
//            knee straight is a negative tibia torque);
//   kResist  the profile's value is a magnitude, N m, always opposing the
//            joint's motion, like extra friction: a patient who resists
//            whichever way the device moves them. At rest it holds the joint
//            against the motor up to that magnitude.
// Between points the value is interpolated linearly; before the first point
// and after the last it holds the end values. An empty profile is zero.
#pragma once

#include <vector>

namespace rehap::sim {

struct LoadPoint {
  double time_s;
  double torque_nm;
};

struct LoadProfile {
  enum class Kind { kFixed, kResist };
  Kind kind = Kind::kFixed;
  std::vector<LoadPoint> points;  // sorted by time_s

  static LoadProfile constant(Kind kind, double torque_nm) { return LoadProfile{kind, {{0.0, torque_nm}}}; }
  // 0 before start_s, ramps to torque_nm over ramp_s, holds for hold_s,
  // ramps back to 0 over ramp_s.
  static LoadProfile pulse(Kind kind, double start_s, double ramp_s, double hold_s, double torque_nm) {
    return LoadProfile{kind,
                       {{start_s, 0.0},
                        {start_s + ramp_s, torque_nm},
                        {start_s + ramp_s + hold_s, torque_nm},
                        {start_s + 2.0 * ramp_s + hold_s, 0.0}}};
  }

  double at(double time_s) const {
    if (points.empty()) return 0.0;
    if (time_s <= points.front().time_s) return points.front().torque_nm;
    if (time_s >= points.back().time_s) return points.back().torque_nm;
    for (size_t i = 1; i < points.size(); ++i) {
      const LoadPoint& p = points[i - 1];
      const LoadPoint& q = points[i];
      if (time_s < q.time_s) {
        const double span = q.time_s - p.time_s;
        return span > 0.0 ? p.torque_nm + (q.torque_nm - p.torque_nm) * (time_s - p.time_s) / span : q.torque_nm;
      }
    }
    return points.back().torque_nm;
  }
};

}  // namespace rehap::sim
