// The motion executor: segments on the path clock, smooth hold, exact
// resume, back-off inside the limits.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "control/trajectory.hpp"
#include "device/link_pair_move.hpp"
#include "device/motion_executor.hpp"
#include "segment_builder.hpp"

namespace rehap::device {
namespace {

constexpr uint32_t kDtUs = 2500;

constexpr auto move = test_support::segment;

class ExecutorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    soft_[0] = safety::LinkLimits{0.0f, 90.0f, 10.0f};
    soft_[1] = safety::LinkLimits{0.0f, 100.0f, 10.0f};
    queue_.set_limits(soft_);
    ex_.set_limits(soft_);
    const float hold[2] = {10.0f, 20.0f};
    queue_.flush(hold);
    ex_.hold_still(hold);
  }
  void steps(int n) {
    for (int i = 0; i < n; ++i) ex_.step(kDtUs, queue_);
  }
  safety::LinkLimits soft_[2];
  MotionQueue queue_;
  MotionExecutor ex_;
};

// The executor samples both links in one evaluation, with per-motion
// constants formed once: the same floats as Move::sample, bit for bit.
TEST(LinkPairMove, SamplesBothLinksAsMoveSampleBitForBit) {
  const float starts[4][2] = {{20.0f, 30.0f}, {40.0f, 55.0f}, {10.0f, 10.0f}, {-3.3f, 87.1f}};
  const float ends[4][2] = {{40.0f, 55.0f}, {20.0f, 30.0f}, {10.0f, 85.0f}, {61.7f, 0.2f}};
  const float durations[4] = {10.0f, 0.4f, 7.3f, 123.456f};
  const auto bits = [](float x) {
    uint32_t b;
    std::memcpy(&b, &x, sizeof b);
    return b;
  };
  for (int m = 0; m < 4; ++m) {
    const LinkPairMove pair(starts[m], ends[m], durations[m]);
    for (int k = -10; k <= 2010; ++k) {
      const float t = static_cast<float>(k) * durations[m] * 0.0005f;
      float p[2], v[2];
      pair.sample(t, p, v);
      for (uint8_t i = 0; i < 2; ++i) {
        const control::MoveSample r = control::Move{starts[m][i], ends[m][i], durations[m]}.sample(t);
        ASSERT_EQ(bits(p[i]), bits(r.position_deg)) << "move " << m << " link " << int(i) << " t " << t;
        ASSERT_EQ(bits(v[i]), bits(r.velocity_deg_s)) << "move " << m << " link " << int(i) << " t " << t;
      }
    }
  }
  // A finished move (no duration) sits at its end; a NaN time at its start.
  float p[2], v[2];
  LinkPairMove(starts[0], ends[0], 0.0f).sample(1.0f, p, v);
  EXPECT_EQ(p[0], ends[0][0]);
  EXPECT_EQ(v[1], 0.0f);
  LinkPairMove(starts[0], ends[0], 10.0f).sample(std::nanf(""), p, v);
  EXPECT_EQ(p[1], starts[0][1]);
  EXPECT_EQ(v[0], 0.0f);
}

TEST_F(ExecutorTest, StillWithoutASegment) {
  EXPECT_FALSE(ex_.start(queue_));
  steps(10);
  EXPECT_TRUE(ex_.settled());
  EXPECT_FLOAT_EQ(ex_.reference_deg(0), 10.0f);
}

TEST_F(ExecutorTest, FollowsTheTrajectoryAndEndsExactly) {
  ASSERT_EQ(queue_.push(move(1, 6000, 10, 30, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(1200);  // 3 s: half way in time
  EXPECT_NEAR(ex_.reference_deg(0), 10.0f + 20.0f * control::trajectory_shape(0.5f), 1e-3f);
  EXPECT_EQ(ex_.segment_id(), 1u);
  EXPECT_EQ(ex_.segment_elapsed_ms(), 3000u);
  steps(1200);
  EXPECT_TRUE(ex_.settled());
  EXPECT_FALSE(ex_.has_segment());
  EXPECT_EQ(ex_.reference_deg(0), 30.0f);
  EXPECT_EQ(ex_.segments_completed(), 1u);
  EXPECT_EQ(ex_.last_completed_id(), 1u);
}

TEST_F(ExecutorTest, ChainedSegmentsShareThePathClock) {
  ASSERT_EQ(queue_.push(move(1, 1001, 10, 12, 20, 20)), QueueResult::kAccepted);
  ASSERT_EQ(queue_.push(move(2, 1000, 12, 14, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(401);  // 1002.5 ms: 1.5 ms into segment 2
  EXPECT_EQ(ex_.segment_id(), 2u);
  EXPECT_EQ(ex_.segment_elapsed_ms(), 1u);
  steps(400);
  EXPECT_EQ(ex_.segments_completed(), 2u);
  EXPECT_EQ(ex_.reference_deg(0), 14.0f);
}

TEST_F(ExecutorTest, ATenMinuteWaitEndsOnTimeWithoutDrift) {
  ASSERT_EQ(queue_.push(move(1, MotionQueue::kMaxDurationMs, 10, 10, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  const int periods = static_cast<int>(MotionQueue::kMaxDurationMs * 1000u / kDtUs);
  steps(periods - 1);
  EXPECT_TRUE(ex_.has_segment());
  steps(1);
  EXPECT_FALSE(ex_.has_segment());
}

TEST_F(ExecutorTest, HoldDeceleratesSmoothlyAlongThePathAndStops) {
  ASSERT_EQ(queue_.push(move(1, 8000, 10, 40, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(1600);  // 4 s: near full speed
  const float v0 = ex_.reference_velocity_deg_s(0);
  ASSERT_GT(v0, 5.0f);
  ex_.request_hold();
  float previous_v = v0;
  float previous_ref = ex_.reference_deg(0);
  float worst_dv = 0.0f;
  int periods = 0;
  while (!ex_.settled() && periods < 1000) {
    steps(1);
    ++periods;
    const float v = ex_.reference_velocity_deg_s(0);
    EXPECT_LE(v, previous_v + 1e-3f) << "decelerates monotonically";
    EXPECT_GE(ex_.reference_deg(0), previous_ref) << "never backs up along the path";
    worst_dv = std::fmax(worst_dv, std::fabs(v - previous_v));
    previous_v = v;
    previous_ref = ex_.reference_deg(0);
  }
  EXPECT_TRUE(ex_.settled());
  EXPECT_TRUE(ex_.paused_on_path());
  EXPECT_LE(periods * kDtUs, 510000u) << "stopped within the hold ramp";
  // Peak deceleration of the ramp: v0 * 2.6 / 0.5 s, times one period.
  EXPECT_LT(worst_dv, v0 * 2.61f / 0.5f * 0.0025f + 0.02f) << "no velocity step";
  EXPECT_EQ(ex_.reference_velocity_deg_s(0), 0.0f);
  const float held = ex_.reference_deg(0);
  steps(400);
  EXPECT_EQ(ex_.reference_deg(0), held);
  EXPECT_LT(held, 40.0f);
}

TEST_F(ExecutorTest, ResumeContinuesTheJobExactly) {
  ASSERT_EQ(queue_.push(move(1, 8000, 10, 40, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(800);
  ex_.request_hold();
  steps(400);
  ASSERT_TRUE(ex_.paused_on_path());
  const uint32_t paused_at_ms = ex_.segment_elapsed_ms();
  ASSERT_TRUE(ex_.request_resume());
  EXPECT_FALSE(ex_.settled());
  int periods = 0;
  float previous_v = 0.0f;
  while (ex_.has_segment() && periods < 10000) {
    steps(1);
    ++periods;
    EXPECT_LT(std::fabs(ex_.reference_velocity_deg_s(0) - previous_v), 0.2f);
    previous_v = ex_.reference_velocity_deg_s(0);
  }
  EXPECT_EQ(ex_.reference_deg(0), 40.0f);
  EXPECT_EQ(ex_.segments_completed(), 1u);
  // The remaining path time plus what the resume ramp loses: the clock rate
  // follows the trajectory shape, whose mean is 6/11, so 5/11 of 500 ms.
  const double expected_ms = 8000.0 - paused_at_ms + 500.0 * 5.0 / 11.0;
  EXPECT_NEAR(periods * 2.5, expected_ms, 5.0);
}

TEST_F(ExecutorTest, ResumeWithoutAPathDoesNothing) {
  EXPECT_FALSE(ex_.request_resume());
}

TEST_F(ExecutorTest, BackOffReversesTheMovingLinkByTheDistanceAndHolds) {
  ASSERT_EQ(queue_.push(move(1, 8000, 10, 40, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(1600);
  const float measured[2] = {ex_.reference_deg(0) - 1.0f, 20.0f};  // lagging, resisted
  ASSERT_TRUE(ex_.request_backoff(measured, 5.0f));
  EXPECT_EQ(ex_.reference_deg(0), measured[0]) << "the push stops at once";
  float max_speed = 0.0f;
  while (!ex_.settled()) {
    steps(1);
    max_speed = std::fmax(max_speed, std::fabs(ex_.reference_velocity_deg_s(0)));
  }
  EXPECT_NEAR(ex_.reference_deg(0), measured[0] - 5.0f, 1e-4f);
  EXPECT_EQ(ex_.reference_deg(1), 20.0f) << "the link that was not moving stays";
  EXPECT_LE(max_speed, 10.0f + 1e-3f);
  EXPECT_TRUE(ex_.detoured());
  EXPECT_TRUE(ex_.paused_on_path());
}

TEST_F(ExecutorTest, BackOffNeverLeavesTheSoftLimits) {
  const float start[2] = {2.0f, 20.0f};
  queue_.flush(start);
  ex_.hold_still(start);
  ASSERT_EQ(queue_.push(move(1, 8000, 2, 30, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(200);
  const float measured[2] = {ex_.reference_deg(0), 20.0f};
  ASSERT_TRUE(ex_.request_backoff(measured, 5.0f));
  float lowest = 1e9f;
  while (!ex_.settled()) {
    steps(1);
    lowest = std::fmin(lowest, ex_.reference_deg(0));
  }
  EXPECT_GE(lowest, soft_[0].min_deg);
  EXPECT_EQ(ex_.reference_deg(0), soft_[0].min_deg);
}

TEST_F(ExecutorTest, ResumeAfterBackOffReturnsToThePathAndFinishes) {
  ASSERT_EQ(queue_.push(move(1, 8000, 10, 40, 20, 30)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(1600);
  const float measured[2] = {ex_.reference_deg(0), ex_.reference_deg(1)};
  ASSERT_TRUE(ex_.request_backoff(measured, 5.0f));
  EXPECT_FALSE(ex_.request_resume()) << "not while still backing off";
  while (!ex_.settled()) steps(1);
  ASSERT_TRUE(ex_.request_resume());
  float previous[2] = {ex_.reference_deg(0), ex_.reference_deg(1)};
  int periods = 0;
  while (ex_.has_segment() && periods < 20000) {
    steps(1);
    ++periods;
    for (uint8_t i = 0; i < 2; ++i) {
      EXPECT_LT(std::fabs(ex_.reference_deg(i) - previous[i]), 0.05f) << "no jump";
      previous[i] = ex_.reference_deg(i);
    }
  }
  EXPECT_EQ(ex_.reference_deg(0), 40.0f);
  EXPECT_EQ(ex_.reference_deg(1), 30.0f);
  EXPECT_FALSE(ex_.detoured());
}

TEST_F(ExecutorTest, BackOffOnAWaitJustHolds) {
  ASSERT_EQ(queue_.push(move(1, 3000, 10, 10, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(100);
  const float measured[2] = {10.0f, 20.0f};
  EXPECT_FALSE(ex_.request_backoff(measured, 5.0f));
  EXPECT_TRUE(ex_.paused_on_path());
  EXPECT_FALSE(ex_.detoured());
  EXPECT_TRUE(ex_.request_resume());
}

TEST_F(ExecutorTest, HoldDuringTheReturnStopsBackOnThePath) {
  ASSERT_EQ(queue_.push(move(1, 8000, 10, 40, 20, 20)), QueueResult::kAccepted);
  ASSERT_TRUE(ex_.start(queue_));
  steps(1600);
  const float measured[2] = {ex_.reference_deg(0), 20.0f};
  ex_.request_backoff(measured, 5.0f);
  while (!ex_.settled()) steps(1);
  ASSERT_TRUE(ex_.request_resume());
  steps(10);
  ex_.request_hold();
  while (!ex_.settled()) steps(1);
  EXPECT_TRUE(ex_.paused_on_path());
  EXPECT_FALSE(ex_.detoured());
  EXPECT_NEAR(ex_.reference_deg(0), measured[0], 1e-3f);
}

}  // namespace
}  // namespace rehap::device
