// Fault injection: each hook has the effect the firmware's detectors will
// be tested against.
#include <gtest/gtest.h>

#include <cmath>

#include "plant.hpp"
#include "plant_hal.hpp"
#include "plant_testing.hpp"

namespace rehap::sim {
namespace {

using hal::Link;
using test::at_pose;
using test::run;
using test::unloaded;

TEST(PlantFaults, StuckEncoderFreezesTheCountWhileTheLinkMoves) {
  Plant plant(unloaded());
  plant.set_duty(Link::kTibia, 1.0);
  run(plant, 0.2);
  const int32_t frozen = plant.encoder_count(Link::kTibia);
  plant.set_encoder_stuck(Link::kTibia, true);
  const double angle = plant.angle_deg(Link::kTibia);
  run(plant, 0.2);
  EXPECT_GT(plant.angle_deg(Link::kTibia), angle + 10.0);
  EXPECT_EQ(plant.encoder_count(Link::kTibia), frozen);
  EXPECT_FALSE(plant.quadrature_error(Link::kTibia));
  plant.set_encoder_stuck(Link::kTibia, false);
  const EncoderCalibration cal = plant.calibration(Link::kTibia);
  EXPECT_NEAR(plant.encoder_count(Link::kTibia) / cal.counts_per_deg, plant.angle_deg(Link::kTibia), 0.1);
}

TEST(PlantFaults, EncoderJumpOffsetsTheCountAndRaisesTheStickyFlag) {
  Plant plant(unloaded());
  plant.inject_encoder_jump(Link::kFemur, 37);
  EXPECT_EQ(plant.encoder_count(Link::kFemur), 37);
  EXPECT_TRUE(plant.quadrature_error(Link::kFemur));
  EXPECT_FALSE(plant.quadrature_error(Link::kTibia));
  run(plant, 0.1);
  EXPECT_TRUE(plant.quadrature_error(Link::kFemur));  // sticky
  plant.clear_quadrature_error(Link::kFemur);
  EXPECT_FALSE(plant.quadrature_error(Link::kFemur));
  EXPECT_EQ(plant.encoder_count(Link::kFemur), 37);  // the lost counts stay lost
  plant.inject_encoder_jump(Link::kFemur, -7, false);
  EXPECT_EQ(plant.encoder_count(Link::kFemur), 30);
  EXPECT_FALSE(plant.quadrature_error(Link::kFemur));
}

TEST(PlantFaults, JammedJointDoesNotMoveAndTheMotorDrawsStallCurrent) {
  Plant plant(at_pose(20.0, 40.0));
  const double femur = plant.angle_deg(Link::kFemur);
  plant.set_jammed(Link::kFemur, true);
  plant.set_duty(Link::kFemur, 1.0);
  plant.set_duty(Link::kTibia, 1.0);
  run(plant, 1.0);
  EXPECT_EQ(plant.angle_deg(Link::kFemur), femur);
  EXPECT_EQ(plant.encoder_count(Link::kFemur), 0);
  EXPECT_NEAR(plant.current_a(Link::kFemur), 12.0 / 0.6, 1e-6);
  EXPECT_GT(plant.angle_deg(Link::kTibia), 60.0);  // the other link is free
  plant.set_jammed(Link::kFemur, false);
  run(plant, 0.2);
  EXPECT_GT(plant.angle_deg(Link::kFemur), femur + 1.0);
}

TEST(PlantFaults, JamCatchesAMovingLink) {
  Plant plant(unloaded());
  plant.set_duty(Link::kTibia, 1.0);
  run(plant, 0.5);
  plant.set_jammed(Link::kTibia, true);
  plant.step(0.001);
  const double angle = plant.angle_deg(Link::kTibia);
  EXPECT_EQ(plant.speed_deg_s(Link::kTibia), 0.0);
  run(plant, 0.5);
  EXPECT_EQ(plant.angle_deg(Link::kTibia), angle);
}

TEST(PlantFaults, CutWireGivesNoTorqueAndTheWormStillHolds) {
  Plant plant(at_pose(30.0, 50.0, 1.80, 80.0));
  const double femur = plant.angle_deg(Link::kFemur);
  const double tibia = plant.angle_deg(Link::kTibia);
  plant.set_wire_cut(Link::kFemur, true);
  plant.set_wire_cut(Link::kTibia, true);
  plant.set_duty(Link::kFemur, 1.0);
  plant.set_duty(Link::kTibia, -1.0);
  run(plant, 2.0);
  EXPECT_EQ(plant.current_a(Link::kFemur), 0.0);
  EXPECT_EQ(plant.motor_torque_nm(Link::kTibia), 0.0);
  EXPECT_EQ(plant.angle_deg(Link::kFemur), femur);
  EXPECT_EQ(plant.angle_deg(Link::kTibia), tibia);
}

TEST(PlantFaults, SupplySagSlowsTheMotorsAndWeakensThem) {
  auto no_load_speed = [](double drop_v) {
    Plant plant(unloaded());
    plant.set_supply_drop_v(drop_v);
    plant.set_duty(Link::kTibia, 1.0);
    run(plant, 2.0);
    return plant.speed_deg_s(Link::kTibia);
  };
  const double full = no_load_speed(0.0);
  const double sagged = no_load_speed(4.0);  // 12 V -> 8 V
  EXPECT_NEAR(sagged / full, 8.0 / 12.0, 0.03);
  Plant plant(unloaded());
  const double stall = plant.stall_torque_nm(Link::kTibia);
  plant.set_supply_drop_v(4.0);
  EXPECT_DOUBLE_EQ(plant.supply_voltage_v(), 8.0);
  EXPECT_LT(plant.stall_torque_nm(Link::kTibia), 0.7 * stall);
}

// A patient pulling against the knee's flexion harder than the motor can
// push stops it (the stall detector's case); when the pull ends, it moves.
TEST(PlantFaults, PatientTorqueProfileCanStallALink) {
  Plant plant(unloaded());
  plant.set_patient_load(Link::kTibia, LoadProfile::pulse(LoadProfile::Kind::kFixed, 0.5, 0.05, 1.0, -25.0));
  plant.set_duty(Link::kTibia, 1.0);
  run(plant, 0.5);
  const double before = plant.angle_deg(Link::kTibia);
  EXPECT_GT(before, 80.0);
  run(plant, 0.6);  // the load is at -25 N m from 0.55 s
  const double during = plant.angle_deg(Link::kTibia);
  run(plant, 0.4);
  EXPECT_LT(plant.angle_deg(Link::kTibia) - during, 0.5);
  run(plant, 0.5);  // past 1.6 s the load is gone
  EXPECT_GT(plant.angle_deg(Link::kTibia), during + 20.0);
}

// Through the self-locking worm even a patient's push cannot drive the
// joint when the motor is off.
TEST(PlantFaults, PatientCannotBackDriveTheWorm) {
  Plant plant(at_pose(30.0, 30.0));
  const double tibia = plant.angle_deg(Link::kTibia);
  plant.set_patient_load(Link::kTibia, LoadProfile::constant(LoadProfile::Kind::kFixed, 60.0));
  run(plant, 1.0);
  EXPECT_EQ(plant.angle_deg(Link::kTibia), tibia);
}

TEST(PlantFaults, ResistingPatientOpposesMotionBothWays) {
  auto travel = [](double duty, double resist_nm) {
    Plant plant(unloaded());
    plant.set_patient_load(Link::kTibia, LoadProfile::constant(LoadProfile::Kind::kResist, resist_nm));
    plant.set_duty(Link::kTibia, duty);
    run(plant, 0.5);
    return plant.angle_deg(Link::kTibia);
  };
  EXPECT_LT(travel(1.0, 10.0), 0.6 * travel(1.0, 0.0));
  EXPECT_GT(travel(-1.0, 10.0), 0.6 * travel(-1.0, 0.0));
  EXPECT_EQ(travel(1.0, 30.0), 0.0);  // beyond the stall torque: held
  EXPECT_EQ(travel(-1.0, 30.0), 0.0);
}

TEST(PlantFaults, LoadProfileInterpolatesAndHoldsItsEnds) {
  const LoadProfile profile = LoadProfile::pulse(LoadProfile::Kind::kFixed, 1.0, 0.5, 2.0, 8.0);
  EXPECT_EQ(profile.at(0.0), 0.0);
  EXPECT_DOUBLE_EQ(profile.at(1.25), 4.0);
  EXPECT_DOUBLE_EQ(profile.at(2.0), 8.0);
  EXPECT_DOUBLE_EQ(profile.at(3.75), 4.0);
  EXPECT_EQ(profile.at(10.0), 0.0);
  EXPECT_EQ(LoadProfile{}.at(1.0), 0.0);
}

// The adapters give the firmware the plant as its motors and encoders.
TEST(PlantFaults, HalAdaptersDriveThePlant) {
  Plant plant(unloaded());
  PlantMotorOutput motors(plant);
  PlantEncoderInput encoders(plant);
  EXPECT_FALSE(motors.enabled());
  motors.set_duty(Link::kTibia, 0.8f);
  EXPECT_TRUE(motors.enabled());
  run(plant, 0.2);
  EXPECT_GT(encoders.count(Link::kTibia), 100);
  motors.disable();
  EXPECT_FALSE(motors.enabled());
  plant.step(0.001);
  EXPECT_EQ(plant.current_a(Link::kTibia), 0.0);
  plant.inject_encoder_jump(Link::kTibia, 5);
  EXPECT_TRUE(encoders.quadrature_error(Link::kTibia));
}

}  // namespace
}  // namespace rehap::sim
