// The controller interface: one object per link, selected per run.
//
// The device calls update() once per PD period (2.5 ms by default) for each
// link with the reference and the measurement, and writes the duty it
// returns to hal::MotorOutput. Every controller is allocation-free and keeps
// all its state inside the object, so the device can hold both kinds for
// both links in static storage and switch between runs (LinkControllers in
// link_controllers.hpp does exactly that).
//
// Units at this interface are the device's: degrees and seconds, duty in
// [-1, 1] with positive driving the angle up (hal::MotorOutput's sign).
// Angle conventions (also used by the leg model): femur = hip flexion,
// 0 deg with the thigh level along the bed, positive lifting the knee;
// tibia = knee flexion relative to the thigh, 0 deg straight, positive bending
// the knee (the shank's absolute elevation is femur - tibia).
//
// Two controllers implement it:
//   "paper" (PaperFuzzyPd, paper_fuzzy_pd.hpp): the paper's decoupled fuzzy
//     PD, reproduced faithfully, staircase reference included, so runs can be
//     compared side by side.
//   "rehap" (RehapPid, rehap_pid.hpp): ours, with a reference evaluated every
//     period, velocity / gravity / friction feed-forward and a PID with
//     anti-windup. See control/README.md for the design and the comparison.
#pragma once

#include <cstdint>

namespace rehap::control {

// What one link's controller sees each PD period.
struct JointSample {
  float reference_deg = 0.0f;       // r(t), from the motion executor
  float reference_deg_s = 0.0f;     // dr/dt (analytic, from the trajectory)
  float reference_deg_s2 = 0.0f;    // d2r/dt2; 0 when the caller lacks it
  float measured_deg = 0.0f;        // encoder angle of this link
  float measured_deg_s = 0.0f;      // estimated speed of this link
  // The other link's angle (femur's sample: the tibia; tibia's sample: the
  // femur), for the gravity model: the femur's gravity torque depends on the
  // knee angle, the tibia's on the hip angle. Pass its reference when moving,
  // its measurement otherwise; either is close enough for a feed-forward.
  float partner_deg = 0.0f;
};

enum class ControllerKind : uint8_t {
  kPaper = 0,  // the paper's fuzzy PD (baseline)
  kRehap = 1,  // ours (default)
};

// Names as they appear on the wire, in run records and in the UI.
inline const char* controller_name(ControllerKind kind) {
  return kind == ControllerKind::kPaper ? "paper" : "rehap";
}

class Controller {
 public:
  virtual ~Controller() = default;

  // Forget all history (integrator, previous error, held reference, output
  // slew state). Call before a run starts, after a fault is cleared and when
  // switching controllers: the next update() starts from a zero output.
  virtual void reset() = 0;

  // One PD period: returns the duty in [-1, 1]. dt_s is the time since the
  // previous update (the PD period; the scheduler's, not a measured jitter).
  // A non-positive or non-finite dt_s is treated as one nominal period.
  virtual float update(const JointSample& sample, float dt_s) = 0;

  virtual ControllerKind kind() const = 0;
};

}  // namespace rehap::control
