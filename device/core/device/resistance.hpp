// Patient resistance: the device's version of a CPM machine's "reverse on
// load" (Artromot Active-K, E2; REFERENCE.md).
//
// A passive device must never fight the patient. While a link is commanded
// to move, the detector compares the effort it takes with what the motion
// should take:
//
//   - effort: |duty| above what the motion should need by more than
//     duty_excess. The prediction is the controller's own feed-forward when
//     it has one ("rehap": velocity, gravity and friction terms), else the
//     plain model duty_static + duty_per_deg_s x |v_cmd| ("paper");
//   - lag:    the link behind its reference, against the direction of
//     motion, by more than lag_deg (a resisting leg slows the link before
//     the duty saturates);
//
// either one held for debounce_ms trips; and
//
//   - stopped: the link has stayed within still_deg for at least
//     stopped_ms while its reference moved on by more than 2 x still_deg,
//     with the motor pushing along the motion at least as hard as predicted
//     (a link still sitting in the H-bridge dead zone at the start of a
//     move is not being resisted).
//     Through a worm gear a resisting leg does not push the link back, it
//     stops it; this catches that at any speed before the stall fault
//     (200 ms at >= 30 % duty) would, and before the lag grows. The device then stops pushing at
// once, backs the moving links off backoff_deg (default 5 deg) along a smooth
// move inside the soft limits, holds (HELD) and reports an event with the
// angles. The host's discomfort command gets the same response.
//
// The "paper" controller has no feed-forward and a steady-state error of
// about 2-2.5 deg (the paper's own figures), close to the lag threshold:
// run it with a low sensitivity, or 0 (off), when comparing controllers.
//
// The thresholds are the run's sensitivity (per link: the femur carries
// several times the knee's gravity torque). They must stay below the
// safety faults' own: the lag threshold below the following-error minimum
// (4 deg), so that resistance is met with a gentle back-off well before a
// fault cuts the motors.
#pragma once

#include <cstdint>

#include "hal/hardware.hpp"

namespace rehap::device {

struct LinkResistance {
  float duty_static = 0.25f;
  float duty_per_deg_s = 0.02f;
  float duty_excess = 0.40f;
  float lag_deg = 3.0f;
};

struct ResistanceConfig {
  bool enabled = true;
  LinkResistance link[hal::kLinkCount];
  uint32_t debounce_ms = 50;
  // "Stopped": a few encoder counts of stillness while the reference moves.
  float still_deg = 0.3f;
  uint32_t stopped_ms = 100;
  float backoff_deg = 5.0f;
  // Below this commanded speed a link is not "moving": no effort to judge.
  float min_speed_deg_s = 0.5f;

  bool valid() const;

  // This configuration at the host's sensitivity s (configure's
  // resistance_sensitivity): 0 turns detection off; (0, 1] scales the
  // thresholds from relaxed to sensitive, lag 3.5 - 2 s deg (1.5..3.5, always
  // below the 4 deg following-error floor) and duty excess 0.6 - 0.4 s
  // (0.2..0.6). Outside [0, 1] or NaN: off.
  ResistanceConfig at_sensitivity(float s) const;
};

// What tripped, for the event.
struct ResistanceTrip {
  uint8_t link = 0;
  float effort_excess = 0.0f;  // |duty| minus the prediction
  float lag_deg = 0.0f;        // behind the reference, along the motion
  uint8_t signal = 0;          // ResistanceDetector::Signal
};

class ResistanceDetector {
 public:
  void configure(const ResistanceConfig& config) {
    config_ = config;
    stopped_reference_deg_ = 2.0f * config.still_deg;
    reset();
  }
  const ResistanceConfig& config() const { return config_; }

  // Forgets every debounce (after a trip, a hold, a resume).
  void reset();

  // The plain model's prediction of |duty| at this commanded speed, for a
  // controller without a feed-forward of its own.
  float model_duty(uint8_t link, float reference_velocity_deg_s) const;

  // Feeds one PD period of one link; `moving` is false outside a job's
  // path; predicted_duty is the |duty| the motion should need. Returns true
  // when resistance has held for debounce_ms.
  bool update(uint8_t link, uint32_t now_us, bool moving, float duty, float predicted_duty,
              float reference_deg, float measured_deg, float reference_velocity_deg_s);

  // Which signal tripped last.
  enum class Signal : uint8_t { kNone, kEffort, kLag, kStopped };

  const ResistanceTrip& last_trip() const { return trip_; }

 private:
  bool trip(uint8_t link, float excess, float lag, Signal signal);

  ResistanceConfig config_;
  float stopped_reference_deg_ = 2.0f * ResistanceConfig{}.still_deg;  // 2 x still_deg, per configure()
  bool active_[hal::kLinkCount] = {false, false};
  uint32_t since_us_[hal::kLinkCount] = {0, 0};
  // The "stopped" window: where the link and its reference were when the
  // link last moved by more than still_deg.
  bool still_active_[hal::kLinkCount] = {false, false};
  uint32_t still_since_us_[hal::kLinkCount] = {0, 0};
  float still_measured_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float still_reference_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  ResistanceTrip trip_;
};

}  // namespace rehap::device
