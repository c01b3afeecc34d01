// The overspeed monitor: it trips when the encoder counts prove a link's mean
// speed over the last 20 or 50 ms above 1.2 x its speed limit for 20 ms, never on
// a link that keeps to that speed however coarsely it is measured, and
// always once the true speed is above it by two counts per window.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "safety/supervisor.hpp"

namespace rehap::safety {
namespace {

constexpr uint32_t kPeriodUs = 2500;  // PD period
constexpr float kPeriodS = kPeriodUs * 1e-6f;
constexpr float kSimCountsPerDeg = 1.0f / 0.09f;  // the simulated machine's encoders

// One link moved by a true angle; the other rests. Counts are the true angle
// rounded to the encoder's resolution, as the host port's decoder gives them.
class Overspeed : public ::testing::Test {
 protected:
  void configure(float v_max, float counts_per_deg, SafetyConfig config = SafetyConfig{}) {
    cpd_ = counts_per_deg;
    const LinkLimits soft[2] = {LinkLimits{-5.0f, 115.0f, v_max}, LinkLimits{-10.0f, 135.0f, v_max}};
    const float cpd[2] = {counts_per_deg, counts_per_deg};
    sup_ = Supervisor();  // a latched fault survives configure()
    sup_.configure(config, soft, cpd, kPeriodS);
    input_ = SupervisorInput{};
    input_.motors_enabled = true;
    release_us_ = 0;
    history_.clear();
    estimate_peak_ = 0.0f;
    angle_ = 55.0;  // 54 deg of room either way inside the femur's envelope
    set_angle(0, angle_);
    set_angle(1, 45.0f);
  }
  void set_angle(int link, double deg) {
    LinkSample& s = input_.link[link];
    s.measured_deg = static_cast<float>(std::round(deg * cpd_) / cpd_);
    s.reference_deg = s.measured_deg;
    s.count = static_cast<int32_t>(std::lround(deg * cpd_));
  }
  // The next sample's time: the PD task's release, every 2.5 ms, plus up to
  // lateness_us_ (pseudo-random, repeatable).
  uint32_t next_time_us() {
    release_us_ += kPeriodUs;
    lcg_ = lcg_ * 1664525u + 1013904223u;
    return release_us_ + (lateness_us_ == 0 ? 0u : (lcg_ >> 8) % (lateness_us_ + 1));
  }
  // One PD period: the femur's true angle moves by `step_deg`.
  FaultCode period(double step_deg) {
    const uint32_t now = next_time_us();
    angle_ += step_deg;
    return sample(now);
  }
  // The femur at angle_ at `now_us`. Its measured speed is the device's own
  // estimate, the angle difference over 20 ms, so a supervisor that judged
  // by it would be caught out by these tests.
  FaultCode sample(uint32_t now_us) {
    set_angle(0, angle_);
    history_.push_back(input_.link[0].measured_deg);
    const size_t back = std::min<size_t>(history_.size() - 1, 8);
    input_.link[0].measured_velocity_deg_s =
        back == 0 ? 0.0f
                  : (history_.back() - history_[history_.size() - 1 - back]) / (back * kPeriodS);
    estimate_peak_ = std::max(estimate_peak_, std::abs(input_.link[0].measured_velocity_deg_s));
    input_.now_us = now_us;
    sup_.host_contact(input_.now_us);
    return sup_.check(input_).code;
  }
  // `periods` PD periods at a steady true speed; the code after the last one,
  // and in `tripped_after` how many periods it took (or -1).
  FaultCode steady(double speed_deg_s, int periods, int* tripped_after = nullptr) {
    if (tripped_after) *tripped_after = -1;
    FaultCode code = FaultCode::kNone;
    for (int i = 0; i < periods && code == FaultCode::kNone; ++i) {
      const uint32_t now = next_time_us();
      angle_ += speed_deg_s * (now - input_.now_us) * 1e-6;
      code = sample(now);
      if (code != FaultCode::kNone && tripped_after) *tripped_after = i + 1;
    }
    return code;
  }

  Supervisor sup_;
  SupervisorInput input_;
  uint32_t release_us_ = 0;
  uint32_t lateness_us_ = 0;
  uint32_t lcg_ = 12345u;
  double angle_ = 45.0;
  float cpd_ = 10.0f;
  std::vector<float> history_;
  float estimate_peak_ = 0.0f;
};

TEST_F(Overspeed, TripsTwentyMillisecondsAfterTheCountsProveItNotBefore) {
  configure(10.0f, 10.0f);
  ASSERT_EQ(steady(0.0, 40), FaultCode::kNone);  // a full window at rest
  // 3 counts a period (120 deg/s, under the encoder-jump bound). Over the
  // fast window, 20 ms, 12 deg/s is 2.4 counts: the second moving sample
  // (6 counts, more than 5 travelled) is the first to prove it and starts
  // the debounce.
  ASSERT_EQ(steady(120.0, 1), FaultCode::kNone);
  const int debounce = static_cast<int>(20000 / kPeriodUs);
  ASSERT_EQ(steady(120.0, debounce), FaultCode::kNone);
  EXPECT_EQ(steady(120.0, 1), FaultCode::kOverspeed);
  EXPECT_EQ(sup_.fault().link, 0u);
  EXPECT_NEAR(sup_.fault().value, 120.0f * (1 + debounce + 1) / 20.0f, 0.01f)
      << "the value is the mean measured speed over the 50 ms window, which proves it too (10 "
         "moving periods of 20)";
}

// Up to 1.2 x v_max exactly, at any speed limit, either direction, from any
// phase of the encoder's counts: never. The 20 ms estimate meanwhile reads
// one count (0.09 deg / 20 ms = 4.5 deg/s) above the true speed at times,
// more than the 20 % margin of a limit under 22 deg/s.
TEST_F(Overspeed, NeverTripsAtOrBelowTheFactorWhateverTheCountsPhase) {
  int cases = 0;
  float worst_estimate_over = 0.0f;
  for (float v_max : {1.0f, 2.5f, 5.0f, 10.0f, 17.0f, 30.0f}) {
    for (float fraction : {0.25f, 0.5f, 0.9f, 1.0f, 1.1f, 1.2f}) {
      for (double phase : {0.0, 0.013, 0.031, 0.05, 0.077}) {
        for (double sign : {1.0, -1.0}) {
          for (float cpd : {kSimCountsPerDeg, -kSimCountsPerDeg}) {  // either way round
            for (uint32_t late : {0u, 300u}) {
              configure(v_max, cpd);
              lateness_us_ = late;
              angle_ += phase;
              const double v = sign * fraction * v_max;
              ASSERT_EQ(steady(v, 600), FaultCode::kNone)
                  << "v_max " << v_max << " true speed " << v << " phase " << phase << " cpd " << cpd
                  << " lateness " << late;
              worst_estimate_over = std::max(worst_estimate_over, estimate_peak_ - 1.2f * v_max);
              ++cases;
            }
          }
        }
      }
    }
  }
  lateness_us_ = 0;
  EXPECT_EQ(cases, 1440);
  EXPECT_GT(worst_estimate_over, 2.0f) << "the 20 ms estimate does cross 1.2 x v_max here";
}

// A link that lurches (stick-slip, a back-off catching up with its
// reference) but keeps to v_max on the mean: several counts at once, then
// none. Seen on the simulated machine: a femur backing off at 10 deg/s read
// 13.5 deg/s by the 20 ms estimate for 20 ms.
TEST_F(Overspeed, LurchingAtTheLimitOnTheMeanNeverTrips) {
  const double count = 1.0 / kSimCountsPerDeg;
  float estimate_peak = 0.0f;
  for (int burst = 1; burst <= 3; ++burst) {
    configure(10.0f, kSimCountsPerDeg);
    // `burst` counts in one period, then rest for as long as the mean of
    // 10 deg/s allows.
    const int rest = static_cast<int>(std::ceil(burst * count / (10.0 * kPeriodS))) - 1;
    for (int cycle = 0; cycle < 100; ++cycle) {
      ASSERT_EQ(period(burst * count), FaultCode::kNone) << burst << " counts at once";
      for (int i = 0; i < rest; ++i) ASSERT_EQ(period(0.0), FaultCode::kNone);
    }
    estimate_peak = std::max(estimate_peak, estimate_peak_);
  }
  EXPECT_GT(estimate_peak, 12.0f);
}

// Above 1.2 x v_max by two counts per window, from any phase, either way,
// with the encoder either way round, with PD periods up to 300 us late:
// within the window, the debounce and two periods (with lateness a window
// may start a period further back, and 20 whole milliseconds may take a
// ninth sample).
TEST_F(Overspeed, AlwaysTripsAboveTheFactorByTwoCountsAWindow) {
  int cases = 0;
  for (float v_max : {2.5f, 10.0f, 30.0f}) {
    for (double phase : {0.0, 0.02, 0.045, 0.07}) {
      for (double sign : {1.0, -1.0}) {
        for (float cpd : {kSimCountsPerDeg, -kSimCountsPerDeg}) {
          for (uint32_t late : {0u, 300u}) {
            configure(v_max, cpd);
            lateness_us_ = late;
            angle_ += phase;  // before the rest: no step at the onset
            ASSERT_EQ(steady(0.0, 40), FaultCode::kNone);
            const double v = sign * (1.2 * v_max + 2.0 / (kSimCountsPerDeg * 0.050) + 0.05);
            int after = -1;
            const std::string where = "v_max " + std::to_string(v_max) + " phase " + std::to_string(phase) +
                                      " speed " + std::to_string(v) + " cpd " + std::to_string(cpd) +
                                      " late " + std::to_string(late);
            EXPECT_EQ(steady(v, 400, &after), FaultCode::kOverspeed) << where;
            EXPECT_LE(after * kPeriodUs, 50000u + 20000u + 2 * kPeriodUs) << where;
            ++cases;
          }
        }
      }
    }
  }
  lateness_us_ = 0;
  EXPECT_EQ(cases, 96);
}

// A window longer than the ring holds (100 ms of a 77.5 ms ring): the
// oldest sample kept is used, all the time. 14 deg/s against 10 deg/s:
// 20 ms prove it only now and then (3 or 4 counts; 4 needed), so do 50 ms
// (7 or 8; 8 needed), the ring's 77.5 ms always (12 or 13; 12 needed).
TEST_F(Overspeed, AWindowLongerThanTheRingUsesTheWholeRing) {
  SafetyConfig longer;
  longer.overspeed_window_ms = 100;
  configure(10.0f, kSimCountsPerDeg, longer);
  ASSERT_EQ(steady(0.0, 40), FaultCode::kNone);
  int after = -1;
  EXPECT_EQ(steady(14.0, 400, &after), FaultCode::kOverspeed);
  EXPECT_LE(after * kPeriodUs, 77500u + 20000u + 2 * kPeriodUs);
  configure(10.0f, kSimCountsPerDeg);  // the default 50 ms
  ASSERT_EQ(steady(0.0, 40), FaultCode::kNone);
  EXPECT_EQ(steady(14.0, 400), FaultCode::kNone);
}

// configure() and clear() start the window afresh, as motors off does: a
// move made before them is not counted after.
TEST_F(Overspeed, ConfigureAndClearRestartTheWindow) {
  const LinkLimits soft[2] = {LinkLimits{-5.0f, 115.0f, 10.0f}, LinkLimits{-10.0f, 135.0f, 10.0f}};
  const float cpd[2] = {10.0f, 10.0f};
  for (bool by_clear : {false, true}) {
    configure(10.0f, 10.0f);
    ASSERT_EQ(steady(0.0, 40), FaultCode::kNone);
    ASSERT_EQ(steady(120.0, 4), FaultCode::kNone);  // proven from the second sample on
    if (by_clear) {
      ASSERT_TRUE(sup_.clear(input_));
    } else {
      sup_.configure(SafetyConfig{}, soft, cpd, kPeriodS);
    }
    EXPECT_EQ(steady(0.0, 40), FaultCode::kNone) << (by_clear ? "clear" : "configure");
  }
}

// The condition must hold on every sample for the 20 ms: a jerk that proves
// the speed for a few samples at a time never trips, though with a shorter
// debounce the same jerk does.
TEST_F(Overspeed, TheDebounceRestartsWhenOneSampleProvesNothing) {
  const auto jerks = [this]() {
    FaultCode code = FaultCode::kNone;
    if ((code = steady(0.0, 40)) != FaultCode::kNone) return code;
    for (int cycle = 0; cycle < 50 && code == FaultCode::kNone; ++cycle) {
      // 4 counts out in 2 periods, a period there, back in 2: proven by the
      // 20 ms window (3 counts travelled; 12 deg/s is 2.4) on the two
      // samples at the far end, and again as they leave that window; never
      // by the 50 ms one (12 deg/s is 6 counts)
      for (int i = 0; i < 2 && code == FaultCode::kNone; ++i) code = period(0.2);
      if (code == FaultCode::kNone) code = period(0.0);
      for (int i = 0; i < 2 && code == FaultCode::kNone; ++i) code = period(-0.2);
      for (int i = 0; i < 30 && code == FaultCode::kNone; ++i) code = period(0.0);
    }
    return code;
  };
  configure(10.0f, 10.0f);
  EXPECT_EQ(jerks(), FaultCode::kNone);
  SafetyConfig hair_trigger;
  hair_trigger.overspeed_time_ms = 1;  // two samples in a row
  configure(10.0f, 10.0f, hair_trigger);
  EXPECT_EQ(jerks(), FaultCode::kOverspeed);
}

// The threshold in fixed point is never below the exact product, whatever
// the float products rounded: else a link at exactly 1.2 x v_max could show
// a step the rounded threshold counts as proof (v_max 10, 10 counts/deg:
// 2013.27 units, a plain floor gives 2013, and 7 counts over 50 005 us
// would prove it).
TEST(OverspeedThreshold, NeverBelowTheExactProduct) {
  uint64_t state = 0x9e3779b97f4a7c15ull;
  const auto uniform = [&state](double lo, double hi) {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return lo + (hi - lo) * static_cast<double>(state >> 11) / 9007199254740992.0;
  };
  int checked = 0;
  for (int i = 0; i < 2000000; ++i) {
    const float factor = static_cast<float>(uniform(1.0, 3.0));
    const float v_max = static_cast<float>(uniform(0.1, 60.0));
    const float cpd = static_cast<float>(uniform(-200.0, 200.0));
    // the exact product in double, in units of 2^-24 counts/us
    const double exact =
        static_cast<double>(factor) * v_max * std::abs(static_cast<double>(cpd)) * 16.777216;
    if (exact >= 4194304.0) continue;  // the claim is for thresholds below 2^22 units
    ASSERT_GE(static_cast<double>(overspeed_threshold_q24(factor, v_max, cpd)), exact)
        << factor << " x " << v_max << " x " << cpd;
    ++checked;
  }
  EXPECT_GT(checked, 1000000);
  EXPECT_EQ(overspeed_threshold_q24(1.2f, 10.0f, 10.0f), 2015u);  // floor 2013 + 2
  EXPECT_EQ(overspeed_threshold_q24(1.2f, 0.0f, 10.0f), 0u);      // no motion allowed: 2 counts prove it
}

// Motors off and on again: the window starts afresh, so motion made while
// they were off (the leg moved by hand; the worm holds it otherwise) is
// never counted against the next move.
TEST_F(Overspeed, MotorsOffRestartTheWindow) {
  configure(10.0f, 10.0f);
  ASSERT_EQ(steady(0.0, 40), FaultCode::kNone);
  input_.motors_enabled = false;
  for (int i = 0; i < 10; ++i) ASSERT_EQ(period(0.25), FaultCode::kNone);  // 2.5 deg by hand
  input_.motors_enabled = true;
  EXPECT_EQ(steady(5.0, 400), FaultCode::kNone);
}

}  // namespace
}  // namespace rehap::safety
