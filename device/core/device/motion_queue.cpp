// The motion queue; see motion_queue.hpp.
#include "device/motion_queue.hpp"

#include "control/trajectory.hpp"

namespace rehap::device {

using safety::abs_f;
using safety::is_finite;

const char* queue_result_name(QueueResult result) {
  switch (result) {
    case QueueResult::kAccepted: return "accepted";
    case QueueResult::kFull: return "full";
    case QueueResult::kDiscontinuous: return "discontinuous";
    case QueueResult::kOutsideEnvelope: return "outside_envelope";
    case QueueResult::kOutsideSoftLimits: return "outside_soft_limits";
    case QueueResult::kTooFast: return "too_fast";
    case QueueResult::kBadDuration: return "bad_duration";
    case QueueResult::kNotFinite: return "not_finite";
    case QueueResult::kNotAccepting: return "not_accepting";
  }
  return "unknown";
}

MotionQueue::MotionQueue() {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    hard_[i] = safety::hard_envelope(static_cast<hal::Link>(i));
    soft_[i] = hard_[i];
  }
}

void MotionQueue::set_limits(const safety::LinkLimits soft[hal::kLinkCount]) {
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) soft_[i] = soft[i];
}

void MotionQueue::flush(const float hold_deg[hal::kLinkCount]) {
  head_ = 0;
  count_ = 0;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) anchor_deg_[i] = hold_deg[i];
}

QueueResult MotionQueue::check(const Segment& s) const {
  if (count_ >= kCapacity) return QueueResult::kFull;
  if (s.duration_ms == 0 || s.duration_ms > kMaxDurationMs) return QueueResult::kBadDuration;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!is_finite(s.start_deg[i]) || !is_finite(s.end_deg[i])) return QueueResult::kNotFinite;
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!(abs_f(s.start_deg[i] - anchor_deg_[i]) <= tolerance_deg_)) {
      return QueueResult::kDiscontinuous;
    }
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!hard_[i].contains(s.start_deg[i]) || !hard_[i].contains(s.end_deg[i])) {
      return QueueResult::kOutsideEnvelope;
    }
  }
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    if (!soft_[i].contains(s.start_deg[i]) || !soft_[i].contains(s.end_deg[i])) {
      return QueueResult::kOutsideSoftLimits;
    }
  }
  const float duration_s = s.duration_s();
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
    const float peak = control::kPeakSpeedFactor * abs_f(s.end_deg[i] - s.start_deg[i]) / duration_s;
    const float limit = safety::min_f(soft_[i].max_speed_deg_s, hard_[i].max_speed_deg_s);
    if (peak > limit) return QueueResult::kTooFast;
  }
  return QueueResult::kAccepted;
}

QueueResult MotionQueue::push(const Segment& s) {
  const QueueResult result = check(s);
  if (result != QueueResult::kAccepted) return result;
  slots_[(head_ + count_) % kCapacity] = s;
  ++count_;
  for (uint8_t i = 0; i < hal::kLinkCount; ++i) anchor_deg_[i] = s.end_deg[i];
  return QueueResult::kAccepted;
}

bool MotionQueue::pop(Segment* out) {
  if (count_ == 0) return false;
  if (out != nullptr) *out = slots_[head_];
  head_ = (head_ + 1) % kCapacity;
  --count_;
  return true;
}

}  // namespace rehap::device
