// The leg's rigid-body model: gravity torques against the reference numbers,
// and M, C, G consistent with each other (energy is conserved).
#include <gtest/gtest.h>

#include <cmath>

#include "leg_dynamics.hpp"
#include "plant.hpp"

namespace rehap::sim {
namespace {

using hal::Link;

// The patient's leg alone, no links or motors on it.
PlantParams leg_only(double height_m, double weight_kg) {
  PlantParams params;
  params.set_patient(height_m, weight_kg);
  params.femur_link_mass_kg = 0.0;
  params.tibia_link_mass_kg = 0.0;
  params.tibia_motor_mass_kg = 0.0;
  return params;
}

// REFERENCE.md's figures use Winter's masses (thigh 0.100 M, shank + foot
// 0.061 M) with his lengths; with those, the model must reproduce them.
TEST(PlantLeg, WinterLegStraightAndLevelMatchesTheReference) {
  PlantParams params = leg_only(1.75, 75.0);
  params.thigh_mass_fraction = 0.100;
  params.shank_mass_fraction = 0.061;
  const auto torque = gravity_torque_nm(leg_bodies(params), 0.0, 0.0);
  EXPECT_NEAR(torque[0], 44.6, 0.1);   // hip
  EXPECT_NEAR(-torque[1], 11.7, 0.1);  // knee: gravity bends it
}

// The defaults use the paper's masses (10.3 %, 5.8 %).
TEST(PlantLeg, PaperMassesLegStraightAndLevel) {
  const auto torque = gravity_torque_nm(leg_bodies(leg_only(1.75, 75.0)), 0.0, 0.0);
  EXPECT_NEAR(torque[0], 43.50, 0.05);
  EXPECT_NEAR(-torque[1], 11.13, 0.05);
}

// Reading Winter's 0.606 as a fraction of the 0.285 H tibia link, as the
// firmware's feed-forward (control/leg_model.hpp) does, gives its numbers.
TEST(PlantLeg, ShankOnTheTibiaLinkLengthMatchesTheFirmwareLegModel) {
  PlantParams params = leg_only(1.75, 75.0);
  params.shank_length_fraction = params.tibia_length_fraction;
  const auto torque = gravity_torque_nm(leg_bodies(params), 0.0, 0.0);
  EXPECT_NEAR(torque[0], 45.3, 0.05);
  EXPECT_NEAR(-torque[1], 12.9, 0.05);
}

TEST(PlantLeg, SegmentLengthsAreClampedToTheAdjustableRange) {
  EXPECT_NEAR(leg_bodies(leg_only(1.80, 80.0)).tibia_length_m, 0.5, 1e-12);   // 0.513 m wanted
  EXPECT_NEAR(leg_bodies(leg_only(1.80, 80.0)).femur_length_m, 0.441, 1e-12);
  EXPECT_NEAR(leg_bodies(leg_only(1.10, 30.0)).femur_length_m, 0.3, 1e-12);   // 0.27 m wanted
}

TEST(PlantLeg, HipTorqueDependsOnTheKnee) {
  const LegBodies leg = leg_bodies(PlantParams{});
  const double straight = gravity_torque_nm(leg, 30.0, 0.0)[0];
  const double bent = gravity_torque_nm(leg, 30.0, 90.0)[0];
  EXPECT_GT(straight - bent, 1.0);
  // Shank vertical (a - b = -90): no knee torque.
  EXPECT_NEAR(gravity_torque_nm(leg, 0.0, 90.0)[1], 0.0, 1e-9);
}

TEST(PlantLeg, GravityIsTheGradientOfPotentialEnergy) {
  const LegBodies leg = leg_bodies(PlantParams{});
  const double e = 1e-6;
  for (double a : {-0.3, 0.2, 1.1}) {
    for (double b : {0.0, 0.7, 1.5}) {
      const auto g = leg_terms(leg, a, b, 0.0, 0.0).gravity;
      EXPECT_NEAR(g[0], (potential_energy_j(leg, a + e, b) - potential_energy_j(leg, a - e, b)) / (2 * e), 1e-5);
      EXPECT_NEAR(g[1], (potential_energy_j(leg, a, b + e) - potential_energy_j(leg, a, b - e)) / (2 * e), 1e-5);
    }
  }
}

TEST(PlantLeg, MassMatrixIsPositiveDefiniteEverywhere) {
  const LegBodies leg = leg_bodies(PlantParams{});
  for (double b = -3.0; b <= 3.0; b += 0.25) {
    const LegTerms m = leg_terms(leg, 0.0, b, 0.0, 0.0);
    EXPECT_GT(m.m22, 0.0);
    EXPECT_GT(m.m11 * m.m22 - m.m12 * m.m12, 0.0);
  }
}

// With the worm released (an ideal, back-drivable gear), no friction and
// the motors' wires cut, the leg is a free double pendulum: its energy
// (leg + rotors, kinetic + potential) must stay constant. This checks M, C
// and G against each other and the integrator.
TEST(PlantLeg, FreeDoublePendulumConservesEnergy) {
  PlantParams params;
  params.worm_efficiency = 1.0;
  params.femur_chain_efficiency = 1.0;
  params.femur_coulomb_friction_nm = 0.0;
  params.femur_viscous_friction_nm_s_rad = 0.0;
  params.tibia_coulomb_friction_nm = 0.0;
  params.tibia_viscous_friction_nm_s_rad = 0.0;
  params.motor_coulomb_friction_nm = 0.0;
  params.motor_viscous_friction_nm_s_rad = 0.0;
  params.motor_rotor_inertia_kg_m2 = 1e-7;  // light rotors: a lively swing
  params.femur_initial_deg = 60.0;
  params.tibia_initial_deg = 30.0;
  Plant plant(params);
  plant.set_wire_cut(Link::kFemur, true);
  plant.set_wire_cut(Link::kTibia, true);
  const double e0 = plant.energy_j();
  double swing = 0.0;
  double worst = 0.0;
  for (int i = 0; i < 10000; ++i) {  // 10 s
    plant.step(0.001);
    swing = std::max(swing, std::fabs(plant.angle_deg(Link::kFemur) - 60.0));
    worst = std::max(worst, std::fabs(plant.energy_j() - e0));
  }
  EXPECT_GT(swing, 90.0) << "the pendulum did not swing";
  // The energy scale is the drop from 60 deg to hanging: tens of joules.
  EXPECT_LT(worst, 1e-4 * std::fabs(e0) + 1e-3) << "energy drifted by " << worst << " J of " << e0;
}

}  // namespace
}  // namespace rehap::sim
