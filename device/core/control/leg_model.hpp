// The patient's leg as two rigid segments, for the gravity feed-forward.
//
// Segment lengths come from the patient's height (the paper's eq. 1 and 2:
// femur 0.245 H, tibia 0.285 H), clamped to the links' 0.3-0.5 m adjustable
// range; masses from the body weight (the paper's Table 2: thigh 10.3 %,
// shank + foot 5.8 %); centres of mass at 0.433 of the femur from the hip
// and 0.606 from the knee of Winter's leg segment, which is 0.246 H long
// (knee to ankle; the 0.285 H tibia link reaches the sole, and Winter's
// fraction is not a fraction of it). from_patient() also adds the machine's
// own moving masses (the constants below, the same numbers as rehap-sim's
// plant_default.json): the femur link, the tibia motor carried at the knee,
// the tibia link, so the feed-forward lifts what the motors really lift.
// patient_only() is the anthropometry alone.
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
// the knee). For 75 kg, 1.75 m, leg level: patient alone femur 43.5 Nm,
// tibia -11.1 Nm; with the machine's masses 60.0 / -13.6 Nm (as the plant).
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
  // Winter's leg segment (knee to ankle) as a fraction of height: the
  // length his shank centre-of-mass fraction (0.606) refers to.
  static constexpr float kShankSegmentFraction = 0.246f;
  // The machine's moving masses (estimates until the robot is weighed; keep
  // them equal to device/sim/plant_default.json): uniform links with their
  // centres at mid-length, the tibia's wiper motor at the knee.
  static constexpr float kFemurLinkMassKg = 1.5f;
  static constexpr float kTibiaLinkMassKg = 1.0f;
  static constexpr float kTibiaMotorMassKg = 1.6f;

  // The patient's leg on the machine: the paper's anthropometry for this
  // height and weight plus the links and the tibia motor (what the device
  // feeds forward).
  static LegModel from_patient(float height_m, float body_mass_kg);
  // The paper's anthropometry alone.
  static LegModel patient_only(float height_m, float body_mass_kg);

  // Adds a rigid mass (link, clamps, motor) at radius_m from the joint.
  void add_to_thigh(float mass_kg, float radius_m);
  void add_to_shank(float mass_kg, float radius_m);

  // Holding torque at the joint of `link`, in N m, at these angles.
  float gravity_torque_nm(hal::Link link, float femur_deg, float tibia_deg) const;
};

}  // namespace rehap::control
