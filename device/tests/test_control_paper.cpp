// "paper": the paper's fuzzy PD as a link controller.
#include <gtest/gtest.h>

#include <cmath>

#include "control/paper_fuzzy_pd.hpp"
#include "control/units.hpp"

namespace {

using rehap::control::JointSample;
using rehap::control::kRadPerDeg;
using rehap::control::PaperFuzzyPd;

constexpr float kDt = 0.0025f;

JointSample at(float reference_deg, float measured_deg) {
  JointSample s;
  s.reference_deg = reference_deg;
  s.measured_deg = measured_deg;
  return s;
}

TEST(PaperFuzzyPd, StartsWithNominalGainsAndAProportionalKick) {
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  EXPECT_FLOAT_EQ(pd.kp_per_rad(), 4.0f);
  // First period: de = 0, e = 10 deg (0.1745 rad): e is part Nu, part P, so
  // the scheduled kp lies between the nominal and the high level.
  const float duty = pd.update(at(10.0f, 0.0f), kDt);
  EXPECT_GT(pd.kp_per_rad(), 4.0f);
  EXPECT_LT(pd.kp_per_rad(), 8.0f);
  EXPECT_NEAR(duty, pd.kp_per_rad() * 10.0f * kRadPerDeg, 1e-6f);
}

TEST(PaperFuzzyPd, HoldsTheReferenceFor25msAsAStaircase) {
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  pd.update(at(1.0f, 0.0f), kDt);
  EXPECT_FLOAT_EQ(pd.held_reference_deg(), 1.0f);
  // Nine more periods (22.5 ms): the new reference is ignored.
  for (int i = 0; i < 9; ++i) {
    pd.update(at(2.0f + static_cast<float>(i), 0.0f), kDt);
    EXPECT_FLOAT_EQ(pd.held_reference_deg(), 1.0f) << i;
  }
  // The tenth (25 ms after the first sample) takes the new one.
  pd.update(at(20.0f, 0.0f), kDt);
  EXPECT_FLOAT_EQ(pd.held_reference_deg(), 20.0f);
}

TEST(PaperFuzzyPd, StaircaseStepKicksTheDerivativeTerm) {
  // The paper's D acts on the finite difference of the error: a reference
  // step of 1 deg over 2.5 ms reads as ~7 rad/s of error rate.
  PaperFuzzyPd pd(PaperFuzzyPd::tibia_defaults());
  float duty = 0.0f;
  for (int i = 0; i < 10; ++i) duty = pd.update(at(0.0f, 0.0f), kDt);
  EXPECT_FLOAT_EQ(duty, 0.0f);
  duty = pd.update(at(1.0f, 0.0f), kDt);  // 25 ms: the step is taken
  const float p_only = pd.kp_per_rad() * 1.0f * kRadPerDeg;
  EXPECT_GT(duty, p_only * 2.0f);
}

TEST(PaperFuzzyPd, ReschedulesGainsEvery10ms) {
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  pd.update(at(0.0f, 0.0f), kDt);
  const float kp0 = pd.kp_per_rad();
  // A big error appears just after the first fuzzy evaluation; the gains
  // must not move until 10 ms have passed (reference held: measure moves).
  pd.update(at(0.0f, -60.0f), kDt);
  pd.update(at(0.0f, -60.0f), kDt);
  pd.update(at(0.0f, -60.0f), kDt);
  EXPECT_FLOAT_EQ(pd.kp_per_rad(), kp0);
  pd.update(at(0.0f, -60.0f), kDt);  // 10 ms
  EXPECT_NE(pd.kp_per_rad(), kp0);
}

TEST(PaperFuzzyPd, ExternallyScheduledGainsChangeOnlyInScheduleGains) {
  // The device's fuzzy task drives the gains: update() never touches them.
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  pd.set_external_schedule(true);
  pd.schedule_gains();  // no error seen since reset: nothing to schedule
  EXPECT_FLOAT_EQ(pd.kp_per_rad(), 4.0f);
  EXPECT_FLOAT_EQ(pd.kv_per_rad_s(), 0.1f);
  for (int i = 0; i < 20; ++i) {  // 50 ms, five of the standalone grid's slots
    const float duty = pd.update(at(0.0f, -10.0f), kDt);
    EXPECT_FLOAT_EQ(pd.kp_per_rad(), 4.0f);
    EXPECT_FLOAT_EQ(pd.kv_per_rad_s(), 0.1f);
    if (i > 0) EXPECT_NEAR(duty, 4.0f * 10.0f * kRadPerDeg, 1e-6f);  // de = 0 at rest
  }
  pd.schedule_gains();  // the fuzzy task: the latest e (10 deg) and de (0)
  EXPECT_GT(pd.kp_per_rad(), 4.0f);
  EXPECT_LT(pd.kp_per_rad(), 8.0f);
  // The same as the standalone grid's first evaluation on that error.
  PaperFuzzyPd inline_pd(PaperFuzzyPd::femur_defaults());
  inline_pd.update(at(0.0f, -10.0f), kDt);
  EXPECT_FLOAT_EQ(pd.kp_per_rad(), inline_pd.kp_per_rad());
  EXPECT_FLOAT_EQ(pd.kv_per_rad_s(), inline_pd.kv_per_rad_s());
  // The flag survives reset(); the gains do not.
  pd.reset();
  EXPECT_TRUE(pd.external_schedule());
  EXPECT_FLOAT_EQ(pd.kp_per_rad(), 4.0f);
}

TEST(PaperFuzzyPd, SaturatesToFullDuty) {
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  EXPECT_FLOAT_EQ(pd.update(at(90.0f, 0.0f), kDt), 1.0f);
  pd.reset();
  EXPECT_FLOAT_EQ(pd.update(at(-90.0f, 0.0f), kDt), -1.0f);
}

TEST(PaperFuzzyPd, NanMeasurementNeverReachesTheMotor) {
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  EXPECT_FLOAT_EQ(pd.update(at(10.0f, std::nanf("")), kDt), 0.0f);
}

TEST(PaperFuzzyPd, ResetForgetsHistory) {
  PaperFuzzyPd pd(PaperFuzzyPd::femur_defaults());
  pd.update(at(5.0f, 0.0f), kDt);
  pd.update(at(5.0f, 1.0f), kDt);
  pd.reset();
  EXPECT_FLOAT_EQ(pd.kp_per_rad(), 4.0f);
  // No stale previous error: the first period after reset has no D term.
  EXPECT_NEAR(pd.update(at(0.0f, 0.0f), kDt), 0.0f, 1e-7f);
  EXPECT_FLOAT_EQ(pd.held_reference_deg(), 0.0f);
}

}  // namespace
