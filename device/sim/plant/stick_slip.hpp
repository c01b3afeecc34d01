// One substep's friction problem for the two drive trains, solved exactly:
// each joint either sticks (its speed becomes 0 and the friction this needs
// is within what the gears and bearings can give) or slides (the friction
// is its full Coulomb value against the motion). Used by plant.cpp; the
// model is described in plant.hpp and README.md.
//
// Everything is an impulse over the substep h (N m s), in joint space, so
// with dv the change of joint speed over the substep:
//
//   (M_leg + J) dv = rhs + p              p: friction impulse
//
// The friction has a part that does not depend on load (bearings, brushes)
// and the worm's mesh friction, k times |g|, g the torque the gear delivers
// to its link: k_drive when g pushes along the motion, k_over when the
// load pushes the gear (overhauling; k_over >= 1 is self-locking). g is the
// static load (gravity, Coriolis, patient, bearings) plus the link's
// inertial torque, (M_leg dv)_i / h, which is counted as far as it is
// well-posed:
//   - sliding, the gear driving: all of it. The motor pays for the leg's
//     acceleration through the worm's efficiency (effective inertia
//     J + M / eta), and for the neighbour's shove.
//   - sliding, overhauling: the neighbour's part (M_ij dv_j) only.
//   - sticking: the neighbour's part only, and only where it pushes the way
//     this joint would have to move, i.e. where it would back-drive the
//     gear: a femur braking hard shoves the tibia, and a self-locked tibia
//     holds that.
// Counting more makes the problem ill-posed, since k exceeds 1 (Painleve's
// paradox): mesh friction fed by the acceleration it causes could
// "explain" jamming a joint dead, or two links stopping each other. Each
// mode's equations are linear; the modes are tried in turn, sticking
// first (a self-locking mesh jams whenever it can), and the first
// consistent one is taken. If none is (a mode boundary can leave a gap),
// the problem with static mesh loads only is solved instead: fixed box
// bounds on a positive-definite matrix, which always has exactly one
// solution.
#pragma once

#include <array>

namespace rehap::sim {

struct StickSlipJoint {
  double speed = 0.0;           // rad/s at the start of the substep
  double rhs = 0.0;             // smooth torques x h
  double fixed_cap = 0.0;       // friction that does not grow with load x h
  double gear_load_up = 0.0;    // static torque the gear delivers moving up x h
  double gear_load_down = 0.0;  // ... moving down
  double k_drive = 0.0;         // mesh friction per unit gear torque, driving
  double k_over = 0.0;          // ... overhauling
  double rotor_inertia = 0.0;   // J N^2, kg m^2
  bool jammed = false;          // sticks with no bound
};

struct StickSlipProblem {
  double m11 = 0.0, m12 = 0.0, m22 = 0.0;  // the leg's mass matrix
  std::array<StickSlipJoint, 2> joint;
};

struct StickSlipSolution {
  std::array<double, 2> speed;    // rad/s at the end of the substep
  std::array<double, 2> impulse;  // friction impulse applied, N m s
};

StickSlipSolution solve_stick_slip(const StickSlipProblem& problem);

}  // namespace rehap::sim
