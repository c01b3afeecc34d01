// The leg's gravity model; see leg_model.hpp.
#include "control/leg_model.hpp"

#include "control/trig.hpp"
#include "control/units.hpp"

namespace rehap::control {

LegModel LegModel::patient_only(float height_m, float body_mass_kg) {
  LegModel leg;
  leg.femur_length_m = clamp_f(0.245f * height_m, kMinSegmentM, kMaxSegmentM);
  leg.thigh_mass_kg = 0.103f * body_mass_kg;
  leg.thigh_com_m = 0.433f * leg.femur_length_m;
  leg.shank_mass_kg = 0.058f * body_mass_kg;
  leg.shank_com_m = 0.606f * kShankSegmentFraction * height_m;
  return leg;
}

LegModel LegModel::from_patient(float height_m, float body_mass_kg) {
  LegModel leg = patient_only(height_m, body_mass_kg);
  const float tibia_length_m = clamp_f(0.285f * height_m, kMinSegmentM, kMaxSegmentM);
  leg.add_to_thigh(kFemurLinkMassKg, 0.5f * leg.femur_length_m);
  leg.add_to_thigh(kTibiaMotorMassKg, leg.femur_length_m);
  leg.add_to_shank(kTibiaLinkMassKg, 0.5f * tibia_length_m);
  return leg;
}

namespace {

// Combines a segment's mass and centre with a point mass at radius_m.
void add_mass(float& mass_kg, float& com_m, float extra_kg, float radius_m) {
  const float total = mass_kg + extra_kg;
  if (!is_positive(total)) return;
  com_m = (mass_kg * com_m + extra_kg * radius_m) / total;
  mass_kg = total;
}

}  // namespace

void LegModel::add_to_thigh(float mass_kg, float radius_m) {
  add_mass(thigh_mass_kg, thigh_com_m, mass_kg, radius_m);
}

void LegModel::add_to_shank(float mass_kg, float radius_m) {
  add_mass(shank_mass_kg, shank_com_m, mass_kg, radius_m);
}

float LegModel::gravity_torque_nm(hal::Link link, float femur_deg, float tibia_deg) const {
  const float shank_moment = kGravity_m_s2 * shank_mass_kg * shank_com_m * cos_deg(femur_deg - tibia_deg);
  if (link == hal::Link::kTibia) return -shank_moment;
  const float thigh_moment =
      kGravity_m_s2 * (thigh_mass_kg * thigh_com_m + shank_mass_kg * femur_length_m) * cos_deg(femur_deg);
  return thigh_moment + shank_moment;
}

}  // namespace rehap::control
