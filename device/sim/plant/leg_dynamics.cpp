// The leg's rigid-body model; the equations are in leg_dynamics.hpp.
#include "leg_dynamics.hpp"

#include <algorithm>
#include <cmath>

namespace rehap::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;

// A segment of mass m whose centre lies at com_fraction of its length and
// whose radius of gyration about that centre is gyration_fraction of it.
RigidBody segment(double mass_kg, double length_m, double com_fraction, double gyration_fraction) {
  const double radius_m = gyration_fraction * length_m;
  return RigidBody{mass_kg, com_fraction * length_m, mass_kg * radius_m * radius_m};
}

}  // namespace

RigidBody combine(const RigidBody& a, const RigidBody& b) {
  RigidBody sum;
  sum.mass_kg = a.mass_kg + b.mass_kg;
  if (sum.mass_kg <= 0.0) return sum;
  sum.com_m = (a.mass_kg * a.com_m + b.mass_kg * b.com_m) / sum.mass_kg;
  const double da = a.com_m - sum.com_m;
  const double db = b.com_m - sum.com_m;
  sum.inertia_kg_m2 = a.inertia_kg_m2 + a.mass_kg * da * da + b.inertia_kg_m2 + b.mass_kg * db * db;
  return sum;
}

LegBodies leg_bodies(const PlantParams& p) {
  LegBodies leg;
  const double lo = p.link_min_length_m;
  const double hi = p.link_max_length_m;
  leg.femur_length_m = std::clamp(p.femur_length_fraction * p.patient_height_m, lo, hi);
  leg.tibia_length_m = std::clamp(p.tibia_length_fraction * p.patient_height_m, lo, hi);
  const double l1 = leg.femur_length_m;
  const double l2 = leg.tibia_length_m;
  leg.thigh = segment(p.thigh_mass_fraction * p.patient_weight_kg, l1, p.thigh_com_fraction, p.thigh_gyration_fraction);
  // Winter's shank fractions refer to the anatomical knee-ankle length,
  // which the links do not clamp.
  const double shank_m = p.shank_length_fraction * p.patient_height_m;
  leg.shank = segment(p.shank_mass_fraction * p.patient_weight_kg, shank_m, p.shank_com_fraction, p.shank_gyration_fraction);
  // The tibia motor is a point mass at the knee: its housing's own inertia
  // (a few 1e-3 kg m^2) is small beside the leg's.
  const RigidBody motor{p.tibia_motor_mass_kg, l1, 0.0};
  leg.femur = combine(combine(leg.thigh, segment(p.femur_link_mass_kg, l1, p.femur_link_com_fraction,
                                                 p.femur_link_gyration_fraction)),
                      motor);
  leg.tibia = combine(leg.shank, segment(p.tibia_link_mass_kg, l2, p.tibia_link_com_fraction,
                                         p.tibia_link_gyration_fraction));
  leg.gravity_m_s2 = p.gravity_m_s2;
  return leg;
}

LegTerms leg_terms(const LegBodies& leg, double a, double b, double ad, double bd) {
  const RigidBody& f = leg.femur;
  const RigidBody& t = leg.tibia;
  const double l1 = leg.femur_length_m;
  const double cb = std::cos(b);
  const double sb = std::sin(b);
  const double tibia_about_knee = t.inertia_kg_m2 + t.mass_kg * t.com_m * t.com_m;
  const double coupling = t.mass_kg * l1 * t.com_m;  // m2 L1 c2
  LegTerms terms;
  terms.m11 = f.inertia_kg_m2 + f.mass_kg * f.com_m * f.com_m + tibia_about_knee + t.mass_kg * l1 * l1 +
              2.0 * coupling * cb;
  terms.m12 = -(tibia_about_knee + coupling * cb);
  terms.m22 = tibia_about_knee;
  const double g = leg.gravity_m_s2;
  const double shank_moment = g * t.mass_kg * t.com_m * std::cos(a - b);
  terms.gravity[0] = g * (f.mass_kg * f.com_m + t.mass_kg * l1) * std::cos(a) + shank_moment;
  terms.gravity[1] = -shank_moment;
  const double h = coupling * sb;
  terms.bias[0] = terms.gravity[0] + h * (bd * bd - 2.0 * ad * bd);
  terms.bias[1] = terms.gravity[1] + h * ad * ad;
  return terms;
}

std::array<double, 2> gravity_torque_nm(const LegBodies& leg, double femur_deg, double tibia_deg) {
  return leg_terms(leg, femur_deg * kPi / 180.0, tibia_deg * kPi / 180.0, 0.0, 0.0).gravity;
}

double potential_energy_j(const LegBodies& leg, double a, double b) {
  const double g = leg.gravity_m_s2;
  return g * ((leg.femur.mass_kg * leg.femur.com_m + leg.tibia.mass_kg * leg.femur_length_m) * std::sin(a) +
              leg.tibia.mass_kg * leg.tibia.com_m * std::sin(a - b));
}

double kinetic_energy_j(const LegBodies& leg, double a, double b, double ad, double bd) {
  const LegTerms m = leg_terms(leg, a, b, 0.0, 0.0);
  return 0.5 * (m.m11 * ad * ad + 2.0 * m.m12 * ad * bd + m.m22 * bd * bd);
}

}  // namespace rehap::sim
