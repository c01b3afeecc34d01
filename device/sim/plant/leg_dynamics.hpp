// The two rigid bodies the motors move, and their equations of motion.
//
// Angles, as the firmware's (control/leg_model.hpp): a = femur, hip flexion
// from level (the patient lies supine, 0 = thigh level, positive raises the
// knee); b = tibia, knee flexion relative to the femur line (0 = straight,
// positive bends). The shank's elevation from level is a - b.
//
//   body 1 (femur): the thigh, the femur link, and the tibia motor, which
//           the femur link carries at the knee (the femur motor sits on the
//           frame at the hip and does not move);
//   body 2 (tibia): the shank + foot and the tibia link.
//
// With m_i the mass, c_i the centre of mass from its joint, I_i the inertia
// about that centre and L1 the femur length, the Lagrangian gives
//
//   M(q) q'' + C(q, q') + G(q) = tau      q = (a, b), tau = joint torques
//
//   M11 = I1 + m1 c1^2 + I2 + m2 (L1^2 + c2^2 + 2 L1 c2 cos b)
//   M12 = -(I2 + m2 (c2^2 + L1 c2 cos b))          (minus: b bends "down")
//   M22 = I2 + m2 c2^2
//   C_a = h (b'^2 - 2 a' b'),  C_b = h a'^2,       h = m2 L1 c2 sin b
//   G_a = g [ (m1 c1 + m2 L1) cos a + m2 c2 cos(a - b) ]
//   G_b = -g m2 c2 cos(a - b)
//
// G is the torque each joint must supply to hold the leg still: the femur's
// depends on both angles. With V = g [(m1 c1 + m2 L1) sin a + m2 c2
// sin(a - b)], G = dV/dq, which the energy test relies on.
#pragma once

#include <array>

#include "plant_params.hpp"

namespace rehap::sim {

struct RigidBody {
  double mass_kg = 0.0;
  double com_m = 0.0;           // from the joint, along the link
  double inertia_kg_m2 = 0.0;   // about the centre of mass
};

struct LegBodies {
  double femur_length_m = 0.0;  // hip axis to knee axis (after clamping)
  double tibia_length_m = 0.0;  // knee axis to the sole support
  RigidBody thigh;              // the patient's segments alone
  RigidBody shank;
  RigidBody femur;              // body 1: thigh + femur link + tibia motor
  RigidBody tibia;              // body 2: shank + foot + tibia link
  double gravity_m_s2 = 9.81;
};

// Lengths from height, masses from weight, combined with the link masses.
LegBodies leg_bodies(const PlantParams& params);

// Combines rigid bodies on one link (parallel-axis theorem).
RigidBody combine(const RigidBody& a, const RigidBody& b);

struct LegTerms {
  double m11, m12, m22;         // mass matrix
  std::array<double, 2> bias;   // C + G
  std::array<double, 2> gravity;
};

// M, C + G at pose q (rad) and speed qd (rad/s).
LegTerms leg_terms(const LegBodies& leg, double a_rad, double b_rad, double ad_rad_s, double bd_rad_s);

// Holding torque (G) of each joint, N m, at a pose in degrees.
std::array<double, 2> gravity_torque_nm(const LegBodies& leg, double femur_deg, double tibia_deg);

// Potential energy (0 with both bodies level) and kinetic energy of the
// leg alone, J.
double potential_energy_j(const LegBodies& leg, double a_rad, double b_rad);
double kinetic_energy_j(const LegBodies& leg, double a_rad, double b_rad, double ad_rad_s, double bd_rad_s);

}  // namespace rehap::sim
