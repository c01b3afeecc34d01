// "rehap"'s creep bursts against a toy knee held by its worm: what a burst
// learns from breaking the link loose, and how the next burst uses it.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "control/leg_model.hpp"
#include "control/rehap_pid.hpp"

namespace {

using rehap::control::JointSample;
using rehap::control::LegModel;
using rehap::control::RehapPid;
using rehap::hal::Link;

constexpr float kDt = 0.0025f;
constexpr float kCountDeg = 0.09f;

JointSample sample(float ref, float ref_v, float meas, float partner) {
  JointSample s;
  s.reference_deg = ref;
  s.reference_deg_s = ref_v;
  s.measured_deg = meas;
  s.partner_deg = partner;
  return s;
}

// The worm holds the knee until |duty| reaches breakaway; above it the knee
// moves one count every four periods (9 deg/s) the way the duty drives it.
struct ToyKnee {
  float breakaway;
  float deg = 90.0f;
  int periods_driven = 0;
  bool step(float duty) {
    if (std::fabs(duty) < breakaway) {
      periods_driven = 0;
      return false;
    }
    if (++periods_driven % 4 == 1) deg += duty > 0.0f ? kCountDeg : -kCountDeg;
    return true;
  }
};

struct Burst {
  int periods_to_move = 0;  // driven periods until the knee moved, that one included
  float peak_before_moving = 0.0f;
  float after_six_periods = 0.0f;  // |duty| in its sixth driven period
};

// The knee with the femur vertical (shank level, 60 kg) follows a reference
// extending it (lifting the shank) at 1 deg/s: below the creep speed, so it
// moves in bursts. A motor stronger than the controller assumes: the knee
// breaks loose at 0.5 duty where the feed-forward asks for 0.7.
std::vector<Burst> bursts_against(float breakaway) {
  RehapPid pid(RehapPid::tibia_defaults());
  pid.set_leg(LegModel::from_patient(1.65f, 60.0f));
  ToyKnee knee{breakaway};
  std::vector<Burst> bursts;
  float ref = 90.0f;
  float last = 0.0f;
  bool moved = false;
  for (int i = 0; i < 1200; ++i) {
    ref -= 1.0f * kDt;
    const float duty = pid.update(sample(ref, -1.0f, knee.deg, 90.0f), kDt);
    if (last == 0.0f && duty != 0.0f) {
      bursts.push_back(Burst{});
      moved = false;
    }
    if (duty != 0.0f && !moved) {
      Burst& b = bursts.back();
      b.peak_before_moving = std::fmax(b.peak_before_moving, std::fabs(duty));
      if (++b.periods_to_move == 6) b.after_six_periods = std::fabs(duty);
    }
    if (knee.step(duty)) moved = true;
    last = duty;
  }
  return bursts;
}

// Periods a later burst should take to move a knee breaking loose at
// breakaway: up to restart_margin below it at the release rate (the worm
// holds the link), then the margin at the breakaway rate, and a count.
int periods_for_a_later_burst(float breakaway) {
  const RehapPid::Config c = RehapPid::tibia_defaults();
  const float fast = std::ceil(breakaway / (c.max_release_duty_s * kDt));
  const float ramp = std::ceil(c.restart_margin_duty / (c.breakaway_rate_duty_s * kDt));
  return static_cast<int>(fast + ramp) + 3;
}

}  // namespace

// The first burst (nothing learnt yet) rises at the release rate towards
// first_preload_fraction of the 0.7 feed-forward (0.1 per period, where the
// slew limit alone takes 25 periods to 0.5) and breaks the knee loose at 0.5;
// every later burst starts just below what the knee took (the learnt
// breakaway floors and caps it), and never pushes towards the feed-forward.
TEST(RehapPidBursts, LearntBreakawayStartsTheNextBurstJustBelowIt) {
  const std::vector<Burst> bursts = bursts_against(0.5f);
  ASSERT_GE(bursts.size(), 3u);
  EXPECT_LE(bursts[0].periods_to_move, 6);
  for (size_t k = 1; k < bursts.size(); ++k) {
    SCOPED_TRACE(k);
    EXPECT_LE(bursts[k].periods_to_move, periods_for_a_later_burst(0.5f));
    // 0.1 per period while the worm holds (the slew limit alone: 0.12).
    EXPECT_GE(bursts[k].after_six_periods, 0.5f - RehapPid::tibia_defaults().restart_margin_duty - 0.02f);
    // Never more than what broke it loose the first time (the release rate
    // steps 0.1 per period, so that may be up to 0.1 above 0.5).
    EXPECT_LE(bursts[k].peak_before_moving, bursts[0].peak_before_moving + 0.01f);
  }
}

// A weaker motor than assumed: the knee needs 0.95 of a 0.7 feed-forward.
// The first burst reaches the feed-forward within 35 periods and, nothing
// learnt yet, ramps the rest at first_breakaway_rate (2 duty/s: 50 periods;
// at the learnt-case 0.6 duty/s it would be 167). The later bursts reach it
// within the stall monitor's 200 ms (80 periods) too.
TEST(RehapPidBursts, AWeakMotorIsPushedToWhatItTookWithoutASlowRamp) {
  const std::vector<Burst> bursts = bursts_against(0.95f);
  ASSERT_GE(bursts.size(), 3u);
  const RehapPid::Config c = RehapPid::tibia_defaults();
  EXPECT_LE(bursts[0].periods_to_move, 35 + static_cast<int>(std::ceil(0.25f / (c.first_breakaway_rate_duty_s * kDt))) + 5);
  for (size_t k = 1; k < bursts.size(); ++k) {
    SCOPED_TRACE(k);
    EXPECT_LE(bursts[k].periods_to_move, periods_for_a_later_burst(0.95f));
    EXPECT_LE(bursts[k].peak_before_moving, 0.95f + 0.01f);
  }
}

// The femur a little ahead of a slowly rising reference waits for it (a burst
// back shoved the knee's worm loose); far ahead it bursts back.
TEST(RehapPidBursts, FemurAheadOfASlowReferenceWaitsForIt) {
  auto output_after = [](float ahead_deg) {
    RehapPid pid(RehapPid::femur_defaults());
    pid.set_leg(LegModel::from_patient(1.80f, 80.0f));  // heavy: the femur creeps
    float duty = 0.0f;
    for (int i = 0; i < 40; ++i) duty = pid.update(sample(2.0f, 1.9f, 2.0f + ahead_deg, 3.0f), kDt);
    return duty;
  };
  EXPECT_FLOAT_EQ(output_after(0.5f), 0.0f);
  EXPECT_LT(output_after(1.5f), 0.0f);
}

// The knee's bursts start on the error burst_lead_s ahead: level with a
// reference moving away at 1.5 deg/s it starts pushing at once (0.15 deg
// of lead), where a still reference leaves it resting.
TEST(RehapPidBursts, KneeBurstsStartOnTheErrorAhead) {
  auto output_after = [](float reference_deg_s) {
    RehapPid pid(RehapPid::tibia_defaults());
    pid.set_leg(LegModel::from_patient(1.65f, 60.0f));
    float duty = 0.0f;
    for (int i = 0; i < 4; ++i) duty = pid.update(sample(90.0f, reference_deg_s, 90.0f, 90.0f), kDt);
    return duty;
  };
  EXPECT_FLOAT_EQ(output_after(0.0f), 0.0f);
  EXPECT_LT(output_after(-1.5f), 0.0f);
}
