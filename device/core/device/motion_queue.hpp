// The motion queue: segments accepted from the host, waiting to run.
//
// Fixed capacity, no heap. This is the device's layer of the defence in
// depth (DESIGN §9): the routine was checked when saved and again when the
// gateway compiled it, and every segment is checked once more here, against
// the numbers the device itself trusts, before it can ever move the leg:
//
//   - continuity: its start must equal the previous segment's end (or, with
//     the queue empty, the angle the device is holding), within
//     continuity_tolerance_deg, so the reference can never jump;
//   - the hard envelope and the run's soft limits, at both ends (the
//     trajectory is monotonic between them, so the whole path is inside);
//   - speed: the trajectory's peak speed, kPeakSpeedFactor x |delta| / T,
//     must not exceed the run's speed limit (nor the envelope's);
//   - a duration in (0, kMaxDurationMs] and finite angles.
//
// A rejected segment changes nothing. The host sees free slots as credits
// in every state report, so a well-behaved host never overfills the queue.
#pragma once

#include <cstddef>
#include <cstdint>

#include "device/segment.hpp"
#include "safety/limits.hpp"

namespace rehap::device {

enum class QueueResult : uint8_t {
  kAccepted = 0,
  kFull = 1,
  kDiscontinuous = 2,      // start != previous end
  kOutsideEnvelope = 3,    // an end beyond the hard envelope
  kOutsideSoftLimits = 4,  // an end beyond the run's range of motion
  kTooFast = 5,            // peak speed above the speed limit
  kBadDuration = 6,        // zero, too long
  kNotFinite = 7,          // NaN or infinity in an angle
  kNotAccepting = 8,       // the device's state takes no segments (LOCKED, FAULT)
};

const char* queue_result_name(QueueResult result);

class MotionQueue {
 public:
  static constexpr size_t kCapacity = 32;
  // Ten minutes: longer than any one move or wait a routine needs, short
  // enough that the float time inside a segment keeps millisecond precision.
  static constexpr uint32_t kMaxDurationMs = 600000;
  static constexpr float kDefaultContinuityToleranceDeg = 0.05f;

  MotionQueue();

  // The limits segments are checked against (the run's soft limits; the
  // hard envelope is always checked as well).
  void set_limits(const safety::LinkLimits soft[hal::kLinkCount]);
  void set_continuity_tolerance_deg(float tolerance_deg) { tolerance_deg_ = tolerance_deg; }

  // Where the next segment must start: the end of the last accepted one, or
  // what set_anchor() said.
  const float* anchor_deg() const { return anchor_deg_; }
  // Empties the queue and makes `hold_deg` the start the next segment must
  // have (the device calls it with the angle it is holding).
  void flush(const float hold_deg[hal::kLinkCount]);

  // Checks a segment against everything above; appends it when accepted.
  QueueResult push(const Segment& segment);
  // The check alone, without appending.
  QueueResult check(const Segment& segment) const;

  bool empty() const { return count_ == 0; }
  size_t size() const { return count_; }
  size_t credits() const { return kCapacity - count_; }
  // The oldest segment; only when !empty().
  const Segment& front() const { return slots_[head_]; }
  // Takes the oldest segment out (the executor runs it from its own copy).
  bool pop(Segment* out);

 private:
  Segment slots_[kCapacity];
  size_t head_ = 0;
  size_t count_ = 0;
  float anchor_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float tolerance_deg_ = kDefaultContinuityToleranceDeg;
  safety::LinkLimits soft_[hal::kLinkCount];
  safety::LinkLimits hard_[hal::kLinkCount];
};

}  // namespace rehap::device
