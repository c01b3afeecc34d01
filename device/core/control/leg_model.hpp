// The patient's leg as two rigid segments, for the gravity feed-forward.
//
// Segment lengths come from the patient's height (the paper's eq. 1 and 2:
// femur 0.245 H, tibia 0.285 H), clamped to the links' 0.3-0.5 m adjustable
// range; masses from the body weight (the paper's Table 2: thigh 10.3 %,
// shank + foot 5.8 %); centres of mass at 0.433 of the femur from the hip
// and 0.606 of the tibia from the knee (Winter). The links' and motors' own
// masses can be added as an extra mass at an extra radius on each segment.
//
// Angles follow controller.hpp: femur = hip flexion from level, tibia = knee
// flexion, shank elevation = femur - tibia. With V the potential energy,
//
//   V = g [ m_t c_t sin(f) + m_s (L_f sin(f) + c_s sin(f - t)) ]
//
// the torque a joint must supply to hold the leg still is dV/d(angle):
//
//   femur:  g [ (m_t c_t + m_s L_f) cos(f) + m_s c_s cos(f - t) ]
//   tibia: -g m_s c_s cos(f - t)
//
// so the femur's load depends on both angles and the tibia's on both too.
// Positive means "the motor must push the angle up to hold": a level leg
// needs a positive femur torque and a negative tibia torque (gravity bends
// the knee). For 75 kg, 1.75 m, leg level: femur 45.3 Nm, tibia -12.9 Nm.
#pragma once

#include "hal/hardware.hpp"

namespace rehap::control {

struct LegModel {
  float femur_length_m = 0.4f;
  float thigh_mass_kg = 0.0f;   // patient's thigh plus any link mass on it
  float thigh_com_m = 0.0f;     // from the hip
  float shank_mass_kg = 0.0f;   // shank + foot plus any link mass on it
  float shank_com_m = 0.0f;     // from the knee

  static constexpr float kMinSegmentM = 0.3f;
  static constexpr float kMaxSegmentM = 0.5f;

  // The paper's anthropometry for a patient of this height and weight.
  static LegModel from_patient(float height_m, float body_mass_kg);

  // Adds a rigid mass (link, clamps, motor) at radius_m from the joint.
  void add_to_thigh(float mass_kg, float radius_m);
  void add_to_shank(float mass_kg, float radius_m);

  // Holding torque at the joint of `link`, in N m, at these angles.
  float gravity_torque_nm(hal::Link link, float femur_deg, float tibia_deg) const;
};

}  // namespace rehap::control
