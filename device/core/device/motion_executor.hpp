// The motion executor: turns the queue into a reference angle and speed per
// link, once per PD period, and owns every way the device stops moving
// smoothly.
//
// Running a job, the executor follows the current segment's trajectory on a
// path clock tau that advances at a rate lambda (1 = as planned):
//
//   reference(t) = segment.position(tau),  d tau / dt = lambda.
//
// Hold ramps lambda from its value down to 0 along the trajectory shape, so
// the reference decelerates smoothly *along the planned path* (it can never
// leave the limits the queue checked) and stops with zero speed; resume
// ramps lambda back up and the job continues exactly where it paused, with
// the segment's own timing. Segments chain on the path clock: one that ends
// during a ramp hands the rest of the time to the next.
//
// Back-off (patient resistance, discomfort) is a detour off the path: the
// reference drops to the measured angle at once (the push against the
// patient stops now, as a CPM machine reverses at once; clamped into the
// soft limits, so the reference never leaves them), then moves
// backoff_deg against each link's direction of motion, clamped inside the
// soft limits, along a smooth move whose peak speed respects the back-off
// speed. The executor then holds there. Resume first returns to the point
// where the path paused (the same smooth move) and then ramps lambda up.
#pragma once

#include <cstdint>

#include "device/link_pair_move.hpp"
#include "device/motion_queue.hpp"
#include "device/segment.hpp"
#include "safety/limits.hpp"

namespace rehap::device {

struct MotionTiming {
  // Hold and resume ramps of the path clock, from full speed.
  float hold_ramp_s = 0.5f;
  float resume_ramp_s = 0.5f;
  // Back-off and return moves: peak speed and shortest duration.
  float backoff_speed_deg_s = 10.0f;
  float backoff_min_duration_s = 0.4f;
};

class MotionExecutor {
 public:
  enum class Mode : uint8_t {
    kStill,    // holding hold_deg (maybe paused on a path, maybe detoured)
    kOnPath,   // following the path clock (lambda may be ramping)
    kDetour,   // a back-off or return move
  };

  void set_timing(const MotionTiming& timing) { timing_ = timing; }
  void set_limits(const safety::LinkLimits soft[hal::kLinkCount]);

  // Drops any path and holds still at `hold_deg` (unlock, cancel, fault).
  void hold_still(const float hold_deg[hal::kLinkCount]);

  // Starts the next queued segment from rest; only when still and not paused
  // on a path. Returns false when the queue is empty.
  bool start(MotionQueue& queue);

  // Ramps the path clock down to a stop (hold). No effect unless on the path.
  void request_hold();
  // Continues a paused job: returns to the path first if a back-off left it,
  // then ramps the path clock up. Returns false when there is nothing to
  // resume (no path) or the executor is still moving.
  bool request_resume();
  // Stops pushing at once and backs each moving link off by backoff_deg
  // against its direction of motion, inside the soft limits. Links that were
  // not moving stay where they are measured. Returns whether any link moves.
  bool request_backoff(const float measured_deg[hal::kLinkCount], float backoff_deg);

  // One PD period: advances the clock, pops the next segment when one ends.
  void step(uint32_t dt_us, MotionQueue& queue);

  Mode mode() const { return mode_; }
  // Still (no reference motion) and no ramp or detour pending.
  bool settled() const { return mode_ == Mode::kStill; }
  // A job paused mid-path (hold or back-off), waiting for resume or cancel.
  bool paused_on_path() const { return mode_ == Mode::kStill && has_segment_; }
  // Neither a segment running nor one paused: the job's queue ran out.
  bool has_segment() const { return has_segment_; }
  // Off the path after a back-off.
  bool detoured() const { return off_path_; }

  float reference_deg(uint8_t link) const { return reference_deg_[link]; }
  float reference_velocity_deg_s(uint8_t link) const { return reference_velocity_deg_s_[link]; }
  const float* reference_deg() const { return reference_deg_; }
  // The direction each link is travelling on the job (+1, -1, 0).
  float direction(uint8_t link) const;

  // The segment on the path (running or paused) and its path time.
  uint32_t segment_id() const { return has_segment_ ? segment_.id : 0; }
  uint32_t segment_elapsed_ms() const;
  // Monotonic count of segments run to their end, and the last one's id.
  uint32_t segments_completed() const { return segments_completed_; }
  uint32_t last_completed_id() const { return last_completed_id_; }

 private:
  void set_lambda_ramp(float target);
  void begin_detour(const float from_deg[hal::kLinkCount], const float to_deg[hal::kLinkCount]);
  void update_path_reference();
  float path_position(uint8_t link) const;
  void segment_changed();

  MotionTiming timing_;
  safety::LinkLimits soft_[hal::kLinkCount];
  Mode mode_ = Mode::kStill;

  bool has_segment_ = false;
  Segment segment_;
  // Path time inside the segment, in whole microseconds plus a fraction, so
  // a ten-minute wait does not drift as a float sum would.
  uint32_t tau_us_ = 0;
  float tau_frac_us_ = 0.0f;

  float lambda_ = 0.0f;
  bool ramping_ = false;
  float ramp_from_ = 0.0f;
  float ramp_to_ = 0.0f;
  float ramp_t_s_ = 0.0f;
  float ramp_duration_s_ = 0.0f;

  // The current segment's motion (formed when it starts) and the detour's.
  LinkPairMove segment_move_;
  LinkPairMove detour_;
  float detour_t_s_ = 0.0f;
  bool off_path_ = false;
  bool resume_after_detour_ = false;

  float hold_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float reference_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float reference_velocity_deg_s_[hal::kLinkCount] = {0.0f, 0.0f};
  float last_direction_[hal::kLinkCount] = {0.0f, 0.0f};
  // direction() of the current segment and detour, computed when each is
  // set (the PD task asks for it every period).
  float segment_direction_[hal::kLinkCount] = {0.0f, 0.0f};
  float detour_direction_[hal::kLinkCount] = {0.0f, 0.0f};

  uint32_t segments_completed_ = 0;
  uint32_t last_completed_id_ = 0;
};

}  // namespace rehap::device
