// The substep friction solve; see stick_slip.hpp.
#include "stick_slip.hpp"

#include <algorithm>
#include <cmath>

namespace rehap::sim {

namespace {

// How a joint moves this substep. Sliding comes in three branches, by the
// sign of the gear torque g (see the header): kDrive (g along the motion,
// own inertia counted), kDriveStatic (g along the motion only without the
// own inertia: a decelerating drive), kOver (g against the motion).
enum class Slide { kDrive, kDriveStatic, kOver };
struct Mode {
  int direction;  // 0 stick, +1 up, -1 down
  Slide slide;
};

// Mesh friction for sliding in direction s with gear torque g (x h).
double static_cap(const StickSlipJoint& j, int s) {
  const double g = s > 0 ? j.gear_load_up : j.gear_load_down;
  const bool drives = s > 0 ? g > 0.0 : g < 0.0;
  return j.fixed_cap + (drives ? j.k_drive : j.k_over) * std::fabs(g);
}

// Tries one combination of modes; true (and the solution) if consistent.
// `inertial` false: the fallback problem, mesh loads static only.
bool try_modes(const StickSlipProblem& pr, const Mode mode[2], bool inertial, StickSlipSolution& out) {
  const double leg[2][2] = {{pr.m11, pr.m12}, {pr.m12, pr.m22}};
  double a[2][2];
  double b[2];
  for (int i = 0; i < 2; ++i) {
    const StickSlipJoint& j = pr.joint[i];
    const int s = mode[i].direction;
    if (s == 0) {
      a[i][0] = i == 0 ? 1.0 : 0.0;
      a[i][1] = i == 1 ? 1.0 : 0.0;
      b[i] = -j.speed;
      continue;
    }
    // (M + J)_i dv = rhs - s f,  f = fixed + k sigma (g [+ M_ii dv_i])
    a[i][0] = leg[i][0];
    a[i][1] = leg[i][1];
    a[i][i] += j.rotor_inertia;
    if (!inertial) {
      b[i] = j.rhs - s * static_cap(j, s);
      continue;
    }
    const double g = s > 0 ? j.gear_load_up : j.gear_load_down;
    const bool drive = mode[i].slide != Slide::kOver;
    const double k = drive ? j.k_drive : j.k_over;
    const double s_sigma = drive ? 1.0 : -1.0;  // s times the sign of g
    // The neighbour's push is in the gear torque when sliding, except on
    // the decelerating-drive branch; the joint's own part only driving.
    if (mode[i].slide != Slide::kDriveStatic) a[i][1 - i] += s_sigma * k * leg[i][1 - i];
    if (mode[i].slide == Slide::kDrive) a[i][i] += k * leg[i][i];
    b[i] = j.rhs - s * j.fixed_cap - s_sigma * k * g;
  }
  const double det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
  if (!(std::fabs(det) > 0.0)) return false;
  const double dv[2] = {(b[0] * a[1][1] - a[0][1] * b[1]) / det, (a[0][0] * b[1] - a[1][0] * b[0]) / det};

  for (int i = 0; i < 2; ++i) {
    const StickSlipJoint& j = pr.joint[i];
    const int s = mode[i].direction;
    const int other = 1 - i;
    const double cross = leg[i][other] * dv[other];
    const double own = leg[i][i] * dv[i];
    const double impulse = leg[i][0] * dv[0] + leg[i][1] * dv[1] + j.rotor_inertia * dv[i] - j.rhs;
    if (s == 0) {
      double cap_up;
      double cap_down;
      if (inertial) {
        // The neighbour's push is held only where it would back-drive this
        // gear (pushing the way the joint would have to move): that is
        // what self-locking promises. Pushing against the motor it would
        // feed the mesh friction that resists the motor (k_drive > 1 too),
        // and two links stopping together could then jam each other dead.
        const double up = j.gear_load_up + std::min(cross, 0.0);
        const double down = j.gear_load_down + std::max(cross, 0.0);
        cap_up = j.fixed_cap + (up > 0.0 ? j.k_drive : j.k_over) * std::fabs(up);
        cap_down = j.fixed_cap + (down < 0.0 ? j.k_drive : j.k_over) * std::fabs(down);
      } else {
        cap_up = static_cap(j, +1);
        cap_down = static_cap(j, -1);
      }
      const double slack = 1e-12 * (cap_up + cap_down) + 1e-15;
      if (!j.jammed && (impulse < -cap_up - slack || impulse > cap_down + slack)) return false;
      out.speed[i] = 0.0;
    } else {
      const double v = j.speed + dv[i];
      if (!(s * v > 0.0)) return false;
      if (inertial) {
        const double g = s > 0 ? j.gear_load_up : j.gear_load_down;
        const bool full_drives = s * (g + cross + own) > 0.0;
        const bool static_drives = s * (g + cross) > 0.0;
        switch (mode[i].slide) {
          case Slide::kDrive:
            if (!full_drives) return false;
            break;
          case Slide::kDriveStatic:
            if (full_drives || !static_drives) return false;
            break;
          case Slide::kOver:
            if (static_drives) return false;
            break;
        }
      }
      out.speed[i] = v;
    }
    out.impulse[i] = impulse;
  }
  return true;
}

// A joint's modes in the order they are tried: sticking first (the gear
// holds whenever it can), then sliding the way the joint would go without
// friction, then the other way.
int candidates(const StickSlipJoint& j, double free_speed, bool inertial, Mode out[7]) {
  int n = 0;
  out[n++] = Mode{0, Slide::kDrive};
  if (j.jammed) return n;
  const int first = free_speed < 0.0 ? -1 : +1;
  for (const int s : {first, -first}) {
    if (inertial) {
      // The branch the static load implies first. Where the load overhauls
      // the gear, a "driving" solution can also be consistent, the leg's
      // own inertial torque feeding the mesh friction that accelerates it
      // (the ill-posed case again): tried first, it let an overhauled joint
      // jump from rest to 20 deg/s within a few milliseconds of breaking
      // loose, although its friction had barely been exceeded.
      const double g = s > 0 ? j.gear_load_up : j.gear_load_down;
      if (s * g >= 0.0) {
        out[n++] = Mode{s, Slide::kDrive};
        out[n++] = Mode{s, Slide::kOver};
        out[n++] = Mode{s, Slide::kDriveStatic};
      } else {
        out[n++] = Mode{s, Slide::kOver};
        out[n++] = Mode{s, Slide::kDrive};
        out[n++] = Mode{s, Slide::kDriveStatic};
      }
    } else {
      out[n++] = Mode{s, Slide::kOver};
    }
  }
  return n;
}

}  // namespace

StickSlipSolution solve_stick_slip(const StickSlipProblem& pr) {
  // Which way each joint would go without friction orders the modes.
  const double m11 = pr.m11 + pr.joint[0].rotor_inertia;
  const double m22 = pr.m22 + pr.joint[1].rotor_inertia;
  const double det = m11 * m22 - pr.m12 * pr.m12;
  const double r0 = pr.joint[0].rhs;
  const double r1 = pr.joint[1].rhs;
  const double free[2] = {pr.joint[0].speed + (m22 * r0 - pr.m12 * r1) / det,
                          pr.joint[1].speed + (m11 * r1 - pr.m12 * r0) / det};
  StickSlipSolution out{};
  for (const bool inertial : {true, false}) {
    Mode modes0[7];
    Mode modes1[7];
    const int n0 = candidates(pr.joint[0], free[0], inertial, modes0);
    const int n1 = candidates(pr.joint[1], free[1], inertial, modes1);
    for (int a = 0; a < n0; ++a) {
      for (int b = 0; b < n1; ++b) {
        const Mode mode[2] = {modes0[a], modes1[b]};
        if (try_modes(pr, mode, inertial, out)) return out;
      }
    }
  }
  // Only rounding at a mode boundary gets here: stopping is the safe
  // answer (the next substep starts from rest).
  out.speed = {0.0, 0.0};
  out.impulse = {0.0, 0.0};
  return out;
}

}  // namespace rehap::sim
