// The motion queue: the device's own check of every segment before it can
// move the leg (continuity, envelope, soft limits, speed, duration).
#include <gtest/gtest.h>

#include <cmath>

#include "control/trajectory.hpp"
#include "device/motion_queue.hpp"
#include "segment_builder.hpp"

namespace rehap::device {
namespace {

using test_support::segment;

class MotionQueueTest : public ::testing::Test {
 protected:
  void SetUp() override {
    soft_[0] = safety::LinkLimits{0.0f, 90.0f, 10.0f};
    soft_[1] = safety::LinkLimits{0.0f, 100.0f, 10.0f};
    queue_.set_limits(soft_);
    const float hold[2] = {10.0f, 20.0f};
    queue_.flush(hold);
  }
  safety::LinkLimits soft_[2];
  MotionQueue queue_;
};

TEST_F(MotionQueueTest, AcceptsAContinuousSegmentWithinLimitsAndSpeed) {
  EXPECT_EQ(queue_.push(segment(1, 6000, 10, 30, 20, 40)), QueueResult::kAccepted);
  EXPECT_EQ(queue_.size(), 1u);
  EXPECT_EQ(queue_.credits(), MotionQueue::kCapacity - 1);
  EXPECT_FLOAT_EQ(queue_.anchor_deg()[0], 30.0f);
  EXPECT_FLOAT_EQ(queue_.anchor_deg()[1], 40.0f);
}

TEST_F(MotionQueueTest, RejectsAStartThatDoesNotMatchThePreviousEnd) {
  ASSERT_EQ(queue_.push(segment(1, 6000, 10, 30, 20, 40)), QueueResult::kAccepted);
  EXPECT_EQ(queue_.push(segment(2, 6000, 31, 40, 40, 40)), QueueResult::kDiscontinuous);
  EXPECT_EQ(queue_.push(segment(2, 6000, 30, 40, 41, 40)), QueueResult::kDiscontinuous);
  EXPECT_EQ(queue_.size(), 1u);
  EXPECT_EQ(queue_.push(segment(2, 6000, 30, 40, 40, 40)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, FirstSegmentMustStartAtTheHeldAngle) {
  EXPECT_EQ(queue_.push(segment(1, 6000, 12, 30, 20, 40)), QueueResult::kDiscontinuous);
  EXPECT_EQ(queue_.push(segment(1, 6000, 10.04f, 30, 20, 40)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, RejectsAnEndBeyondTheHardEnvelope) {
  const float hold[2] = {10.0f, 20.0f};
  safety::LinkLimits wide[2] = {safety::hard_envelope(hal::Link::kFemur),
                                safety::hard_envelope(hal::Link::kTibia)};
  queue_.set_limits(wide);
  queue_.flush(hold);
  EXPECT_EQ(queue_.push(segment(1, 60000, 10, envelope::kFemur.max_deg + 1.0f, 20, 20)),
            QueueResult::kOutsideEnvelope);
  EXPECT_EQ(queue_.push(segment(1, 60000, 10, 10, 20, envelope::kTibia.min_deg - 0.5f)),
            QueueResult::kOutsideEnvelope);
}

TEST_F(MotionQueueTest, RejectsAnEndBeyondTheSoftLimits) {
  EXPECT_EQ(queue_.push(segment(1, 60000, 10, 90.5f, 20, 20)), QueueResult::kOutsideSoftLimits);
  EXPECT_EQ(queue_.push(segment(1, 60000, 10, 10, 20, -0.5f)), QueueResult::kOutsideSoftLimits);
  EXPECT_EQ(queue_.push(segment(1, 60000, 10, 90.0f, 20, 0.0f)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, RejectsAPeakSpeedAboveTheLimitAndAcceptsItAtTheLimit) {
  // 20 deg at 10 deg/s peak needs T >= 2.6018 * 20 / 10 = 5.2036 s.
  EXPECT_EQ(queue_.push(segment(1, 5100, 10, 30, 20, 20)), QueueResult::kTooFast);
  EXPECT_EQ(queue_.push(segment(1, 5204, 10, 30, 20, 20)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, SpeedIsAlsoCappedByTheEnvelopeWhateverTheConfiguration) {
  safety::LinkLimits fast[2] = {soft_[0], soft_[1]};
  fast[0].max_speed_deg_s = 1000.0f;  // a bad configuration must not get through here either
  queue_.set_limits(fast);
  const float delta = 60.0f;
  const uint32_t just_too_fast_ms = static_cast<uint32_t>(
      control::kPeakSpeedFactor * delta / envelope::kFemur.max_speed_deg_s * 1000.0f) - 10;
  EXPECT_EQ(queue_.push(segment(1, just_too_fast_ms, 10, 70, 20, 20)), QueueResult::kTooFast);
}

TEST_F(MotionQueueTest, RejectsZeroAndOverlongDurations) {
  EXPECT_EQ(queue_.push(segment(1, 0, 10, 10, 20, 20)), QueueResult::kBadDuration);
  EXPECT_EQ(queue_.push(segment(1, MotionQueue::kMaxDurationMs + 1, 10, 10, 20, 20)),
            QueueResult::kBadDuration);
  EXPECT_EQ(queue_.push(segment(1, MotionQueue::kMaxDurationMs, 10, 10, 20, 20)),
            QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, RejectsNonFiniteAngles) {
  EXPECT_EQ(queue_.push(segment(1, 1000, 10, std::nanf(""), 20, 20)), QueueResult::kNotFinite);
  EXPECT_EQ(queue_.push(segment(1, 1000, 10, 10, 20, INFINITY)), QueueResult::kNotFinite);
  EXPECT_TRUE(queue_.empty());
}

TEST_F(MotionQueueTest, AWaitIsASegmentThatStaysPut) {
  EXPECT_EQ(queue_.push(segment(1, 3000, 10, 10, 20, 20)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, FillsToCapacityThenReportsFullAndNoCredits) {
  for (uint32_t i = 0; i < MotionQueue::kCapacity; ++i) {
    ASSERT_EQ(queue_.push(segment(i + 1, 1000, 10, 10, 20, 20)), QueueResult::kAccepted);
  }
  EXPECT_EQ(queue_.credits(), 0u);
  EXPECT_EQ(queue_.push(segment(99, 1000, 10, 10, 20, 20)), QueueResult::kFull);
  Segment out;
  ASSERT_TRUE(queue_.pop(&out));
  EXPECT_EQ(out.id, 1u);
  EXPECT_EQ(queue_.credits(), 1u);
  EXPECT_EQ(queue_.push(segment(99, 1000, 10, 10, 20, 20)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, PopsInOrderAcrossTheRingWrap) {
  uint32_t next_id = 1;
  uint32_t expect_id = 1;
  for (int round = 0; round < 5; ++round) {
    for (int i = 0; i < 20; ++i) ASSERT_EQ(queue_.push(segment(next_id++, 1000, 10, 10, 20, 20)), QueueResult::kAccepted);
    Segment out;
    for (int i = 0; i < 20; ++i) {
      ASSERT_TRUE(queue_.pop(&out));
      EXPECT_EQ(out.id, expect_id++);
    }
  }
  EXPECT_FALSE(queue_.pop(nullptr));
}

TEST_F(MotionQueueTest, FlushEmptiesAndMovesTheAnchorToTheHeldAngle) {
  ASSERT_EQ(queue_.push(segment(1, 6000, 10, 30, 20, 40)), QueueResult::kAccepted);
  const float hold[2] = {15.0f, 25.0f};
  queue_.flush(hold);
  EXPECT_TRUE(queue_.empty());
  EXPECT_EQ(queue_.push(segment(2, 6000, 30, 40, 40, 40)), QueueResult::kDiscontinuous);
  EXPECT_EQ(queue_.push(segment(2, 6000, 15, 30, 25, 40)), QueueResult::kAccepted);
}

TEST_F(MotionQueueTest, ARejectedSegmentChangesNothing) {
  ASSERT_EQ(queue_.push(segment(1, 6000, 10, 30, 20, 40)), QueueResult::kAccepted);
  EXPECT_EQ(queue_.push(segment(2, 100, 30, 80, 40, 40)), QueueResult::kTooFast);
  EXPECT_EQ(queue_.size(), 1u);
  EXPECT_FLOAT_EQ(queue_.anchor_deg()[0], 30.0f);
}

}  // namespace
}  // namespace rehap::device
