// "rehap": our PID with feed-forward, anti-windup and output shaping.
#include <gtest/gtest.h>

#include <cmath>

#include "control/leg_model.hpp"
#include "control/link_controllers.hpp"
#include "control/rehap_pid.hpp"
#include "control/trig.hpp"

namespace {

using rehap::control::JointSample;
using rehap::control::LegModel;
using rehap::control::RehapPid;
using rehap::hal::Link;

constexpr float kDt = 0.0025f;

JointSample sample(float ref, float ref_v, float meas, float meas_v = 0.0f, float partner = 0.0f) {
  JointSample s;
  s.reference_deg = ref;
  s.reference_deg_s = ref_v;
  s.measured_deg = meas;
  s.measured_deg_s = meas_v;
  s.partner_deg = partner;
  return s;
}

// A controller with the output shaping off, to test one term at a time.
RehapPid::Config bare(Link link) {
  RehapPid::Config c = link == Link::kFemur ? RehapPid::femur_defaults() : RehapPid::tibia_defaults();
  c.kp_per_deg = 0.05f;  // round numbers, independent of the tuned gains
  c.ki_per_deg_s = 0.0f;
  c.kd_per_deg_s = 0.0f;
  c.coulomb_duty = 0.0f;
  c.deadzone_duty = 0.0f;
  c.hold_band_deg = 0.0f;
  c.creep_speed_deg_s = 0.0f;  // no bursts: plain tracking even at rest
  c.breakaway_rate_duty_s = 0.0f;
  c.race_margin_deg_s = 1e9f;
  c.stuck_time_s = 1e9f;
  c.max_slew_duty_s = 1e9f;
  c.max_release_duty_s = 1e9f;
  return c;
}

TEST(Trig, MatchesLibmToFloatAccuracy) {
  for (int i = -7200; i <= 7200; ++i) {
    const float deg = static_cast<float>(i) * 0.1f;
    const double rad = static_cast<double>(deg) * M_PI / 180.0;
    ASSERT_NEAR(static_cast<double>(rehap::control::sin_deg(deg)), std::sin(rad), 1e-6) << deg;
    ASSERT_NEAR(static_cast<double>(rehap::control::cos_deg(deg)), std::cos(rad), 1e-6) << deg;
  }
}

TEST(LegModel, FollowsThePapersAnthropometry) {
  const LegModel leg = LegModel::patient_only(1.75f, 75.0f);
  EXPECT_NEAR(leg.femur_length_m, 0.42875f, 1e-6f);
  EXPECT_NEAR(leg.thigh_mass_kg, 7.725f, 1e-5f);
  EXPECT_NEAR(leg.shank_mass_kg, 4.35f, 1e-5f);
  EXPECT_NEAR(leg.thigh_com_m, 0.433f * 0.42875f, 1e-6f);
  // Winter's 0.606 is of his knee-ankle segment, 0.246 H (as the plant).
  EXPECT_NEAR(leg.shank_com_m, 0.606f * 0.246f * 1.75f, 1e-6f);
  // Segments clamp to the links' 0.3-0.5 m range.
  EXPECT_FLOAT_EQ(LegModel::from_patient(2.2f, 80.0f).femur_length_m, 0.5f);
  EXPECT_FLOAT_EQ(LegModel::from_patient(1.0f, 40.0f).femur_length_m, 0.3f);
}

TEST(LegModel, LevelLegLoadsTheHipUpAndBendsTheKnee) {
  // The plant's figures (device/sim/plant/README.md): leg only 43.5 / 11.1 N m.
  const LegModel leg = LegModel::patient_only(1.75f, 75.0f);
  EXPECT_NEAR(leg.gravity_torque_nm(Link::kFemur, 0.0f, 0.0f), 43.50f, 0.05f);
  EXPECT_NEAR(leg.gravity_torque_nm(Link::kTibia, 0.0f, 0.0f), -11.13f, 0.02f);
  // Thigh vertical, knee bent 90 deg: the shank is level again.
  EXPECT_NEAR(leg.gravity_torque_nm(Link::kFemur, 90.0f, 90.0f), 11.13f, 0.05f);
  EXPECT_NEAR(leg.gravity_torque_nm(Link::kFemur, 90.0f, 0.0f), 0.0f, 1e-4f);
}

// With the machine's links and the tibia motor (what the device feeds
// forward), the plant's "+ links and tibia motor" column: 60.0 / 13.6 N m
// for 1.75 m / 75 kg, 48.4 / 10.7 for 1.65 m / 60 kg.
TEST(LegModel, OnTheMachineAddsTheLinksAndTheKneeMotor) {
  const LegModel leg = LegModel::from_patient(1.75f, 75.0f);
  EXPECT_NEAR(leg.gravity_torque_nm(Link::kFemur, 0.0f, 0.0f), 60.0f, 0.1f);
  EXPECT_NEAR(leg.gravity_torque_nm(Link::kTibia, 0.0f, 0.0f), -13.6f, 0.05f);
  const LegModel small = LegModel::from_patient(1.65f, 60.0f);
  EXPECT_NEAR(small.gravity_torque_nm(Link::kFemur, 0.0f, 0.0f), 48.4f, 0.1f);
  EXPECT_NEAR(small.gravity_torque_nm(Link::kTibia, 0.0f, 0.0f), -10.7f, 0.05f);
}

TEST(LegModel, FemurTorqueDependsOnTheKneeAngle) {
  const LegModel leg = LegModel::from_patient(1.75f, 75.0f);
  EXPECT_GT(leg.gravity_torque_nm(Link::kFemur, 30.0f, 0.0f), leg.gravity_torque_nm(Link::kFemur, 30.0f, 90.0f));
}

TEST(RehapPid, VelocityFeedForwardHasTheSignOfTheMotion) {
  RehapPid pid(bare(Link::kTibia));
  pid.configure(bare(Link::kTibia));
  const float kv = RehapPid::tibia_defaults().kv_ff_per_deg_s;
  const float up = pid.update(sample(10.0f, 30.0f, 10.0f), kDt);
  EXPECT_NEAR(up, 30.0f * kv, 1e-6f);
  pid.reset();
  EXPECT_NEAR(pid.update(sample(10.0f, -30.0f, 10.0f), kDt), -30.0f * kv, 1e-6f);
}

TEST(RehapPid, GravityFeedForwardLiftsFullyLowersLightlyRestsAtZero) {
  RehapPid::Config c = bare(Link::kFemur);
  c.kv_ff_per_deg_s = 0.0f;
  c.kp_per_deg = 0.0f;
  RehapPid pid(c);
  const LegModel leg = LegModel::from_patient(1.75f, 75.0f);
  pid.set_leg(leg);
  const float load = leg.gravity_torque_nm(Link::kFemur, 0.0f, 0.0f) / c.stall_torque_nm;
  // Lifting the level leg: the whole load, pushing up.
  EXPECT_NEAR(pid.gravity_feedforward(sample(0.0f, 5.0f, 0.0f)), load, 1e-3f);
  // Lowering: the worm does not back-drive, so a little duty, still in the
  // direction of motion (down).
  EXPECT_NEAR(pid.gravity_feedforward(sample(0.0f, -5.0f, 0.0f)), -c.gravity_lower_gain * load, 1e-3f);
  EXPECT_LT(c.gravity_lower_gain, 0.2f);
  // At rest the worm holds the leg: no duty spent on gravity.
  EXPECT_FLOAT_EQ(pid.gravity_feedforward(sample(0.0f, 0.0f, 0.0f)), 0.0f);
  // Fades in with the speed.
  EXPECT_NEAR(pid.gravity_feedforward(sample(0.0f, 0.25f, 0.0f)), 0.5f * load, 1e-3f);
}

TEST(RehapPid, TibiaGravityFeedForwardUsesTheHipAngle) {
  RehapPid::Config c = bare(Link::kTibia);
  RehapPid pid(c);
  const LegModel leg = LegModel::from_patient(1.75f, 75.0f);
  pid.set_leg(leg);
  const float load = -leg.gravity_torque_nm(Link::kTibia, 0.0f, 0.0f) / c.stall_torque_nm;
  // Flexing the knee of a level leg moves with gravity (lowering the foot).
  const float lowering = pid.gravity_feedforward(sample(0.0f, 5.0f, 0.0f, 0.0f, 0.0f));
  EXPECT_NEAR(lowering, c.gravity_lower_gain * load, 1e-3f);
  // Extending it lifts the foot: the full load, negative (extension).
  EXPECT_NEAR(pid.gravity_feedforward(sample(0.0f, -5.0f, 0.0f, 0.0f, 0.0f)), -load, 1e-3f);
  // Thigh vertical (partner 90) and knee bent 90: shank level, same load.
  EXPECT_NEAR(pid.gravity_feedforward(sample(90.0f, -5.0f, 90.0f, 0.0f, 90.0f)), -load, 1e-3f);
  // Thigh vertical and knee straight: shank vertical, no load.
  EXPECT_NEAR(pid.gravity_feedforward(sample(0.0f, -5.0f, 0.0f, 0.0f, 90.0f)), 0.0f, 1e-4f);
}

TEST(RehapPid, ProportionalAndDerivativeActOnTheError) {
  RehapPid::Config c = bare(Link::kFemur);
  c.kv_ff_per_deg_s = 0.0f;
  c.kd_per_deg_s = 0.01f;
  RehapPid pid(c);
  EXPECT_NEAR(pid.update(sample(2.0f, 0.0f, 0.0f), kDt), 0.1f, 1e-6f);
  // D on (v_ref - v), v the controller's own estimate from the time between
  // counts (the sample's windowed speed is ignored): the first count after
  // a long rest says nothing, the next one 0.0125 deg a period later is
  // 5 deg/s, and the link moving up faster than asked brakes.
  pid.update(sample(2.0f, 0.0f, 0.0125f, 99.0f), kDt);
  EXPECT_NEAR(pid.update(sample(2.0f, 0.0f, 0.025f, 99.0f), kDt), 0.05f * 1.975f - 0.05f, 1e-5f);
  EXPECT_NEAR(pid.speed_estimate_deg_s(), 5.0f, 1e-3f);
}

TEST(RehapPid, SpeedEstimateIsBoundedBetweenCounts) {
  RehapPid::Config c = bare(Link::kTibia);
  c.stuck_time_s = 0.04f;
  RehapPid pid(c);
  float meas = 0.0f;
  pid.update(sample(0.0f, 0.0f, meas), kDt);
  for (int i = 0; i < 3; ++i) {
    meas += 0.09f;  // a count every period: 36 deg/s
    pid.update(sample(0.0f, 0.0f, meas), kDt);
  }
  EXPECT_NEAR(pid.speed_estimate_deg_s(), 36.0f, 1e-2f);
  // No count for 4 periods: it cannot have been faster than a count in 4.
  for (int i = 0; i < 4; ++i) pid.update(sample(0.0f, 0.0f, meas), kDt);
  EXPECT_NEAR(pid.speed_estimate_deg_s(), 9.0f, 1e-2f);
  // No count for stuck_time_s (16 periods): at rest.
  for (int i = 0; i < 13; ++i) pid.update(sample(0.0f, 0.0f, meas), kDt);
  EXPECT_FLOAT_EQ(pid.speed_estimate_deg_s(), 0.0f);
}

TEST(RehapPid, OutputIsClampedToMaxDuty) {
  RehapPid::Config c = bare(Link::kFemur);
  c.max_duty = 0.8f;
  RehapPid pid(c);
  EXPECT_FLOAT_EQ(pid.update(sample(100.0f, 0.0f, 0.0f), kDt), 0.8f);
  EXPECT_TRUE(pid.saturated());
  EXPECT_FLOAT_EQ(pid.update(sample(-100.0f, 0.0f, 0.0f), kDt), -0.8f);
}

TEST(RehapPid, IntegratorDoesNotWindUpWhileSaturated) {
  RehapPid::Config c = bare(Link::kFemur);
  c.ki_per_deg_s = 0.05f;
  c.integral_limit_duty = 0.3f;
  RehapPid pid(c);
  // Saturated by a 40 deg error for 10 s: P alone gives 2.0.
  for (int i = 0; i < 4000; ++i) pid.update(sample(40.0f, 0.0f, 0.0f), kDt);
  EXPECT_TRUE(pid.saturated());
  EXPECT_FLOAT_EQ(pid.integral_duty(), 0.0f);
  // Once the error reverses, the output follows at once: no stored windup,
  // only this period's P (-0.05) and integral step (0.05 * -1 * 2.5 ms).
  const float duty = pid.update(sample(0.0f, 0.0f, 1.0f), kDt);
  EXPECT_NEAR(duty, -0.05f - 0.000125f, 1e-6f);
}

TEST(RehapPid, IntegratorIsClampedWhenNotSaturated) {
  RehapPid::Config c = bare(Link::kFemur);
  c.kp_per_deg = 0.0f;
  c.ki_per_deg_s = 0.05f;
  c.integral_limit_duty = 0.3f;
  RehapPid pid(c);
  for (int i = 0; i < 40000; ++i) pid.update(sample(5.0f, 0.0f, 0.0f), kDt);
  EXPECT_FLOAT_EQ(pid.integral_duty(), 0.3f);
}

// Racing (faster than commanded by race_margin): lifting, the integral is
// given back at race_bleed_lifting_duty_s (the worm stops a link that loses
// drive); lowering at race_bleed_duty_s.
float race_bleed_per_second(float reference_deg_s) {
  RehapPid::Config c = bare(Link::kTibia);
  c.kp_per_deg = 0.0f;
  c.kv_ff_per_deg_s = 0.0f;
  c.race_margin_deg_s = 4.0f;
  c.race_bleed_duty_s = 3.0f;
  c.race_bleed_lifting_duty_s = 8.0f;
  c.stuck_time_s = 0.04f;
  c.integral_limit_duty = 1.0f;
  RehapPid pid(c);
  pid.set_leg(LegModel::from_patient(1.65f, 60.0f));
  // Knee at 90 with the femur at 90: the shank level, gravity bending the
  // knee, so moving down (extending) lifts it and moving up lowers it.
  float meas = 90.0f;
  const float step = reference_deg_s > 0.0f ? 0.09f : -0.09f;  // a count every period: 36 deg/s
  float before = 0.0f;
  for (int i = 0; i < 18; ++i) {
    meas += step;
    pid.update(sample(meas, reference_deg_s, meas, 0.0f, 90.0f), kDt);
    if (i == 9) before = pid.integral_duty();
  }
  return (before - pid.integral_duty()) * (reference_deg_s > 0.0f ? 1.0f : -1.0f) / (8 * kDt);
}

TEST(RehapPid, RaceBleedIsFasterLifting) {
  EXPECT_NEAR(race_bleed_per_second(-5.0f), 8.0f, 1e-2f);  // extending: lifting the shank
  EXPECT_NEAR(race_bleed_per_second(5.0f), 3.0f, 1e-2f);   // bending: lowering it
}

TEST(RehapPid, IntegratorRemovesASteadyError) {
  RehapPid::Config c = bare(Link::kFemur);
  c.kv_ff_per_deg_s = 0.0f;
  c.ki_per_deg_s = 0.05f;
  RehapPid pid(c);
  const float first = pid.update(sample(1.0f, 0.0f, 0.0f), kDt);
  float later = first;
  for (int i = 0; i < 400; ++i) later = pid.update(sample(1.0f, 0.0f, 0.0f), kDt);
  EXPECT_NEAR(later - first, 0.05f * 1.0f * 1.0f, 1e-3f);  // ki * e * 1 s
}

TEST(RehapPid, DeadZoneIsBridgedContinuously) {
  RehapPid::Config c = bare(Link::kFemur);
  c.kv_ff_per_deg_s = 0.0f;
  c.deadzone_duty = 0.08f;
  c.deadzone_ramp_duty = 0.02f;
  RehapPid pid(c);
  // Small command 0.01 (half the ramp): 0.04 + 0.92 * 0.01.
  EXPECT_NEAR(pid.update(sample(0.2f, 0.0f, 0.0f), kDt), 0.04f + 0.92f * 0.01f, 1e-6f);
  pid.reset();
  // Beyond the ramp: 0.08 + 0.92 * 0.5, negative side too.
  EXPECT_NEAR(pid.update(sample(-10.0f, 0.0f, 0.0f), kDt), -(0.08f + 0.92f * 0.5f), 1e-6f);
  pid.reset();
  EXPECT_FLOAT_EQ(pid.update(sample(0.0f, 0.0f, 0.0f), kDt), 0.0f);
}

TEST(RehapPid, CoulombFrictionFeedForwardFollowsTheMotion) {
  RehapPid::Config c = bare(Link::kTibia);
  c.kv_ff_per_deg_s = 0.0f;
  c.coulomb_duty = 0.03f;
  RehapPid pid(c);
  EXPECT_NEAR(pid.update(sample(0.0f, 10.0f, 0.0f), kDt), 0.03f, 1e-6f);
  pid.reset();
  EXPECT_NEAR(pid.update(sample(0.0f, -10.0f, 0.0f), kDt), -0.03f, 1e-6f);
}

TEST(RehapPid, SlewLimitRampsTheOutput) {
  RehapPid::Config c = bare(Link::kFemur);
  c.max_slew_duty_s = 8.0f;  // 0.02 per 2.5 ms
  RehapPid pid(c);
  EXPECT_NEAR(pid.update(sample(20.0f, 0.0f, 0.0f), kDt), 0.02f, 1e-6f);
  EXPECT_NEAR(pid.update(sample(20.0f, 0.0f, 0.0f), kDt), 0.04f, 1e-6f);
}

TEST(RehapPid, RestsTheMotorInsideTheHoldBand) {
  RehapPid::Config c = RehapPid::femur_defaults();
  c.max_slew_duty_s = 1e9f;
  RehapPid pid(c);
  EXPECT_FLOAT_EQ(pid.update(sample(10.0f, 0.0f, 10.05f), kDt), 0.0f);
  EXPECT_LT(pid.update(sample(10.0f, 0.0f, 10.5f), kDt), 0.0f);
}

TEST(RehapPid, NanInputsNeverReachTheMotor) {
  RehapPid pid(RehapPid::femur_defaults());
  pid.set_leg(LegModel::from_patient(1.75f, 75.0f));
  EXPECT_FLOAT_EQ(pid.update(sample(std::nanf(""), 1.0f, 0.0f), kDt), 0.0f);
}

TEST(LinkControllers, SelectsAndResetsPerRun) {
  rehap::control::LinkControllers femur(Link::kFemur);
  EXPECT_EQ(femur.active_kind(), rehap::control::ControllerKind::kRehap);
  rehap::control::Controller& paper = femur.select(rehap::control::ControllerKind::kPaper);
  EXPECT_EQ(paper.kind(), rehap::control::ControllerKind::kPaper);
  EXPECT_EQ(&femur.active(), &paper);
  EXPECT_STREQ(rehap::control::controller_name(paper.kind()), "paper");
}

}  // namespace
