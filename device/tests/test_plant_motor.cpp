// The drive train: wiper motor electrics, worm gear (self-locking), chain,
// friction, H-bridge dead zone and encoder quantisation.
#include <gtest/gtest.h>

#include <cmath>

#include "plant.hpp"
#include "plant_testing.hpp"

namespace rehap::sim {
namespace {

using hal::Link;
using test::at_pose;
using test::run;
using test::unloaded;

constexpr double kRpmPerDegS = 60.0 / 360.0;
constexpr double kPi = 3.14159265358979323846;

// Output speed of the wiper motor (worm output, before the femur's chain)
// at full duty, 12 V, nothing on the links: the datasheet's 41-57 rpm.
TEST(PlantMotor, NoLoadSpeedAt12VIsInTheWiperMotorBand) {
  Plant plant(unloaded());
  plant.set_duty(Link::kFemur, 1.0);
  plant.set_duty(Link::kTibia, 1.0);
  run(plant, 3.0);
  const double tibia_rpm = plant.speed_deg_s(Link::kTibia) * kRpmPerDegS;
  const double femur_worm_rpm = plant.speed_deg_s(Link::kFemur) * kRpmPerDegS * plant.params().femur_chain_ratio;
  EXPECT_GE(tibia_rpm, 41.0);
  EXPECT_LE(tibia_rpm, 57.0);
  EXPECT_GE(femur_worm_rpm, 41.0);
  EXPECT_LE(femur_worm_rpm, 57.0);
}

// With every friction off the no-load speed is the ideal V / Ke / N.
TEST(PlantMotor, FrictionlessNoLoadSpeedIsSupplyOverBackEmf) {
  PlantParams params = unloaded();
  params.motor_coulomb_friction_nm = 0.0;
  params.motor_viscous_friction_nm_s_rad = 0.0;
  params.tibia_coulomb_friction_nm = 0.0;
  params.tibia_viscous_friction_nm_s_rad = 0.0;
  Plant plant(params);
  plant.set_duty(Link::kTibia, 1.0);
  run(plant, 3.0);
  const double ideal_rad_s = 12.0 / 0.035 / 60.0;
  EXPECT_NEAR(plant.speed_deg_s(Link::kTibia) * kPi / 180.0, ideal_rad_s, 1e-3 * ideal_rad_s);
}

// The largest opposing load a link can still move against at full duty.
double measured_stall_nm(Link link) {
  double lo = 0.0;
  double hi = link == Link::kTibia ? 40.0 : 300.0;
  for (int i = 0; i < 30; ++i) {
    const double load = 0.5 * (lo + hi);
    Plant plant(unloaded());
    plant.set_patient_load(link, LoadProfile::constant(LoadProfile::Kind::kFixed, -load));
    plant.set_duty(link, 1.0);
    run(plant, 0.5);
    (plant.angle_deg(link) > 0.01 ? lo : hi) = load;
  }
  return 0.5 * (lo + hi);
}

TEST(PlantMotor, StallTorqueAt12VIsAboutTheWiperMotors17Nm) {
  const double tibia = measured_stall_nm(Link::kTibia);
  EXPECT_GE(tibia, 15.0);  // "about 17 N m" at the output, less the joint's friction
  EXPECT_LE(tibia, 18.0);
  const Plant plant(unloaded());
  EXPECT_NEAR(tibia, plant.stall_torque_nm(Link::kTibia), 0.05);
  // Femur: 8x through a 90 % chain.
  const double femur = measured_stall_nm(Link::kFemur);
  EXPECT_NEAR(femur, plant.stall_torque_nm(Link::kFemur), 0.3);
  EXPECT_GE(femur, 0.9 * 8.0 * 15.0);
}

// The worm does not back-drive: motor off, gravity cannot move a link, for
// the heaviest patient at the poses where gravity pulls hardest.
TEST(PlantMotor, MotorOffHoldsTheLegUnderGravityFor10s) {
  for (const auto& pose : {std::pair{0.0, 0.0}, std::pair{45.0, 60.0}, std::pair{90.0, 90.0}, std::pair{10.0, 100.0}}) {
    for (const bool bridge_enabled : {false, true}) {  // open circuit, or shorted at duty 0
      Plant plant(at_pose(pose.first, pose.second, 1.80, 80.0));
      const double femur = plant.angle_deg(Link::kFemur);
      const double tibia = plant.angle_deg(Link::kTibia);
      plant.set_bridge_enabled(bridge_enabled);
      run(plant, 10.0);
      EXPECT_EQ(plant.angle_deg(Link::kFemur), femur) << pose.first << "/" << pose.second;
      EXPECT_EQ(plant.angle_deg(Link::kTibia), tibia) << pose.first << "/" << pose.second;
      EXPECT_EQ(plant.encoder_count(Link::kFemur), 0);
      EXPECT_EQ(plant.encoder_count(Link::kTibia), 0);
    }
  }
}

// The rotors coast a little (the femur's reflected rotor inertia, 4.6 kg m^2,
// dwarfs the leg's), then the worm locks.
TEST(PlantMotor, CuttingTheDriveWhileLoweringStopsTheLinkAndItStays) {
  Plant plant(at_pose(60.0, 60.0, 1.80, 80.0));
  plant.set_duty(Link::kFemur, -1.0);
  plant.set_duty(Link::kTibia, -1.0);
  run(plant, 0.5);
  ASSERT_LT(plant.speed_deg_s(Link::kFemur), -25.0);
  ASSERT_LT(plant.speed_deg_s(Link::kTibia), -20.0);
  const double femur_at_cut = plant.angle_deg(Link::kFemur);
  plant.set_bridge_enabled(false);
  run(plant, 0.2);
  EXPECT_GT(plant.angle_deg(Link::kFemur), femur_at_cut - 3.0);
  EXPECT_EQ(plant.speed_deg_s(Link::kFemur), 0.0);
  EXPECT_EQ(plant.speed_deg_s(Link::kTibia), 0.0);
  const double femur = plant.angle_deg(Link::kFemur);
  const double tibia = plant.angle_deg(Link::kTibia);
  run(plant, 5.0);
  EXPECT_EQ(plant.angle_deg(Link::kFemur), femur);
  EXPECT_EQ(plant.angle_deg(Link::kTibia), tibia);
}

// An overhauled worm (the load helps the motion) needs the same drive to
// keep moving as to break loose (one friction angle), so a link eased past
// its breakaway duty creeps off slowly; the solver once took a spurious
// "driving" solution there and the knee jumped from rest to 25 deg/s.
TEST(PlantMotor, AnOverhauledLinkEasedPastBreakawayCreepsOffWithoutAJump) {
  Plant plant(at_pose(0.0, 0.0, 1.65, 60.0));
  const double lowering = plant.gravity_torque_nm()[1] < 0.0 ? 1.0 : -1.0;
  double breakaway = -1.0;
  for (int ms = 0; ms < 6000 && breakaway < 0.0; ++ms) {
    const double duty = 0.1 * ms * 0.001;  // 0.1 duty per second
    plant.set_duty(Link::kTibia, lowering * duty);
    plant.step(0.001);
    if (plant.speed_deg_s(Link::kTibia) != 0.0) breakaway = duty;
  }
  ASSERT_GT(breakaway, 0.1);
  plant.set_duty(Link::kTibia, lowering * breakaway);
  run(plant, 0.02);
  EXPECT_LT(std::fabs(plant.speed_deg_s(Link::kTibia)), 1.0);
  // Kept moving, the speed grows with the duty above breakaway (back-EMF):
  // about 3 deg/s per 0.01 of duty at the knee.
  plant.set_duty(Link::kTibia, lowering * (breakaway + 0.03));
  run(plant, 0.8);
  EXPECT_NEAR(std::fabs(plant.speed_deg_s(Link::kTibia)), 9.3, 3.0);
}

TEST(PlantMotor, PositiveDutyRaisesAndNegativeLowersBothLinks) {
  Plant plant(at_pose(20.0, 30.0));
  plant.set_duty(Link::kFemur, 0.6);
  plant.set_duty(Link::kTibia, 0.6);
  run(plant, 0.5);
  EXPECT_GT(plant.angle_deg(Link::kFemur), 21.0);  // 57 N m of hip load at 7 V: slow
  EXPECT_GT(plant.angle_deg(Link::kTibia), 40.0);
  const double femur = plant.angle_deg(Link::kFemur);
  const double tibia = plant.angle_deg(Link::kTibia);
  plant.set_duty(Link::kFemur, -0.6);
  plant.set_duty(Link::kTibia, -0.6);
  run(plant, 0.5);
  EXPECT_LT(plant.angle_deg(Link::kFemur), femur - 1.0);
  EXPECT_LT(plant.angle_deg(Link::kTibia), tibia - 10.0);
}

// Through a self-locking worm the motor must push the load down too, but
// gravity then helps: lowering at full duty is faster than raising, and
// both are slower than with no load.
TEST(PlantMotor, LoweringIsFasterThanRaisingUnderGravity) {
  auto speed = [](double duty, double gravity) {
    PlantParams params = at_pose(30.0, 0.0, 1.80, 80.0);
    params.gravity_m_s2 = gravity;
    Plant plant(params);
    plant.set_duty(Link::kFemur, duty);
    run(plant, 0.3);
    return std::fabs(plant.speed_deg_s(Link::kFemur));
  };
  const double up = speed(1.0, 9.81);
  const double down = speed(-1.0, 9.81);
  const double free = speed(1.0, 0.0);
  EXPECT_GT(up, 5.0);
  EXPECT_GT(down, up + 3.0);
  EXPECT_LT(down, free);
}

TEST(PlantMotor, DutyInsideTheDeadZoneDrivesNothing) {
  PlantParams params = unloaded();
  params.motor_inductance_h = 0.0;
  Plant plant(params);
  plant.set_duty(Link::kTibia, 0.039);
  plant.set_duty(Link::kFemur, -0.039);
  run(plant, 1.0);
  EXPECT_EQ(plant.current_a(Link::kTibia), 0.0);
  EXPECT_EQ(plant.current_a(Link::kFemur), 0.0);
  EXPECT_EQ(plant.angle_deg(Link::kTibia), 0.0);
  // Past the dead zone the rest of the range maps onto 0..12 V.
  plant.set_jammed(Link::kTibia, true);
  plant.set_duty(Link::kTibia, 0.52);
  run(plant, 0.01);
  EXPECT_NEAR(plant.current_a(Link::kTibia), 12.0 * (0.52 - 0.04) / 0.96 / 0.6, 1e-9);
  plant.set_duty(Link::kTibia, -1.0);
  run(plant, 0.01);
  EXPECT_NEAR(plant.current_a(Link::kTibia), -20.0, 1e-9);
}

// The motor's inductance (1 mH: 1.7 ms) only delays the current.
TEST(PlantMotor, InductanceDelaysTheCurrentButNotTheSteadyState) {
  PlantParams params = unloaded();
  Plant with(params);
  params.motor_inductance_h = 0.0;
  Plant without(params);
  for (Plant* plant : {&with, &without}) {
    plant->set_jammed(Link::kTibia, true);
    plant->set_duty(Link::kTibia, 1.0);
    plant->step(0.001);
  }
  EXPECT_NEAR(without.current_a(Link::kTibia), 20.0, 1e-9);
  EXPECT_NEAR(with.current_a(Link::kTibia), 20.0 * (1.0 - std::exp(-0.001 * 0.6 / 0.001)), 1e-6);
  run(with, 0.05);
  EXPECT_NEAR(with.current_a(Link::kTibia), 20.0, 1e-6);
}

TEST(PlantMotor, EncoderCountsAreTheAngleQuantised) {
  Plant plant(at_pose(10.0, 20.0));
  const EncoderCalibration femur = plant.calibration(Link::kFemur);
  EXPECT_DOUBLE_EQ(femur.counts_per_deg, 4000.0 / 360.0);
  EXPECT_DOUBLE_EQ(femur.zero_offset_deg, 10.0);
  EXPECT_DOUBLE_EQ(plant.calibration(Link::kTibia).zero_offset_deg, 20.0);
  plant.set_duty(Link::kFemur, 1.0);
  plant.set_duty(Link::kTibia, 0.5);
  for (int i = 0; i < 200; ++i) {
    plant.step(0.001);
    for (Link link : {Link::kFemur, Link::kTibia}) {
      const EncoderCalibration cal = plant.calibration(link);
      const double from_count = cal.zero_offset_deg + plant.encoder_count(link) / cal.counts_per_deg;
      const double error = plant.angle_deg(link) - from_count;
      ASSERT_GE(error, 0.0);  // counts are floored: the count's edge lies below
      ASSERT_LT(error, 1.0 / cal.counts_per_deg);
    }
  }
  EXPECT_GT(plant.encoder_count(Link::kFemur), 20);
  EXPECT_GT(plant.encoder_count(Link::kTibia), 100);
}

TEST(PlantMotor, EncoderOnTheMotorShaftCountsThroughTheGears) {
  PlantParams params;
  params.encoder_on_motor_shaft = 1.0;
  params.femur_encoder_counts_per_rev = 48.0;
  params.tibia_encoder_counts_per_rev = 48.0;
  const Plant plant(params);
  EXPECT_DOUBLE_EQ(plant.calibration(Link::kTibia).counts_per_deg, 48.0 * 60.0 / 360.0);
  EXPECT_DOUBLE_EQ(plant.calibration(Link::kFemur).counts_per_deg, 48.0 * 480.0 / 360.0);
}

// A self-locked link is not moved by the other link's motion either: the
// femur reversing at full duty shoves the tibia through the inertia
// coupling, and the tibia's worm holds.
TEST(PlantMotor, SelfLockedTibiaIsNotMovedByTheFemurReversing) {
  Plant plant(at_pose(10.0, 60.0, 1.80, 80.0));
  const double tibia = plant.angle_deg(Link::kTibia);
  for (int i = 0; i < 3000; ++i) {
    if (i % 200 == 0) plant.set_duty(Link::kFemur, (i / 200) % 2 ? -1.0 : 1.0);
    plant.step(0.001);
    ASSERT_EQ(plant.angle_deg(Link::kTibia), tibia) << "at " << plant.time_s() << " s";
  }
}

// Driving, the motor pays for the leg's acceleration through the worm:
// from rest, the first substep's acceleration is T / (J N^2 + M / eta).
TEST(PlantMotor, TheWormsEfficiencyAppliesToAcceleratingTheLeg) {
  PlantParams params = unloaded();
  params.motor_inductance_h = 0.0;
  params.motor_coulomb_friction_nm = 0.0;
  params.tibia_coulomb_friction_nm = 0.0;
  params.substep_s = 1e-5;
  Plant plant(params);
  plant.set_duty(Link::kTibia, 1.0);
  plant.step(1e-5);
  const double torque_nm = 60.0 * 0.035 * 12.0 / 0.6;
  const double leg = leg_terms(plant.bodies(), 0.0, 0.0, 0.0, 0.0).m22;
  const double expected = torque_nm / (2e-5 * 3600.0 + leg / 0.4);
  EXPECT_NEAR(plant.speed_deg_s(Link::kTibia) * kPi / 180.0 / 1e-5, expected, 0.01 * expected);
}

// Quartering the substep changes a driven motion, with stick-slip
// reversals, by far less than a count (0.09 deg).
TEST(PlantMotor, IntegrationHasConvergedAtTheDefaultSubstep) {
  auto final_angles = [](double substep_s) {
    PlantParams params = at_pose(10.0, 80.0);
    params.substep_s = substep_s;
    Plant plant(params);
    for (int i = 0; i < 2000; ++i) {
      const double t = i * 0.001;
      plant.set_duty(Link::kFemur, 0.8 * std::sin(3.0 * t));
      plant.set_duty(Link::kTibia, -0.9 * std::sin(5.0 * t));
      plant.step(0.001);
    }
    return std::pair{plant.angle_deg(Link::kFemur), plant.angle_deg(Link::kTibia)};
  };
  const auto coarse = final_angles(0.0002);
  const auto fine = final_angles(0.00005);
  EXPECT_NEAR(coarse.first, fine.first, 0.03);
  EXPECT_NEAR(coarse.second, fine.second, 0.03);
}

}  // namespace
}  // namespace rehap::sim
