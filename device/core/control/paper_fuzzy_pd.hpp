// "paper": the paper's decoupled fuzzy PD (§3.1, §3.3), one per link,
// reproduced as published so that our controller can be compared with it.
//
// What the paper's firmware does, and so what this does:
//   - The reference is refreshed only by the Bezier task, every 25 ms: the
//     controller samples r(t) and holds it (a staircase), whatever the
//     caller passes in between.
//   - PD task (every update): e = r_held - y, de = (e - e_prev) / dt, both in
//     radians (Table 3 is in radians), u = kp e + kv de, clamped to [-1, 1].
//     de is the finite difference of the error, so every step of the
//     staircase kicks the D term: that is the paper's behaviour, kept.
//   - Fuzzy task, every 10 ms: memberships of e and de (fuzzy.hpp), Table 5,
//     and new kp, kv (each the weighted mean of its three gain levels).
//     On the device this is the task table's "fuzzy" task (priority 3),
//     which calls schedule_gains() on the latest e and de the PD update saw;
//     set_external_schedule(true) turns the inline grid off. Standalone
//     (the default, for tests and tools), update() keeps its own 10 ms grid.
//   - No feed-forward, no integral, no friction or dead-zone compensation:
//     the paper leans on the self-locking worm to hold the limb.
//
// Table 3, interpreted (the paper gives ranges, not an explanation):
//   the "Range (radians)" column is each input's universe, the span over
//   which N / Nu / P are spread: femur e over [-pi, pi], femur de over
//   [-pi/2, pi/2] rad/s, tibia e over [-pi/2, pi/2]. The tibia's velocity
//   row reads "0, 3"; it is taken as written, a universe [0, 3] rad/s with
//   N at 0, Nu at 1.5 and P at 3 (so a tibia at rest sits in N). The
//   universes are configuration, so a symmetric [-3, 3] reading can be run
//   against it without a rebuild.
//
// The gain levels are not in the paper (Fig. 14 shows only the shapes);
// the defaults below are ours, chosen so the nominal loop reaches full duty
// at about 15 deg (femur) / 12 deg (tibia) of error: they are starting
// points for rehap-sim, not the paper's numbers.
#pragma once

#include "control/controller.hpp"
#include "control/fuzzy.hpp"

namespace rehap::control {

class PaperFuzzyPd final : public Controller {
 public:
  struct Config {
    fuzzy::Universe error_rad;       // Table 3, position row
    fuzzy::Universe error_rate_rad_s;  // Table 3, velocity row
    fuzzy::GainLevels kp_per_rad;    // N / Nu / P levels of kp (duty per rad)
    fuzzy::GainLevels kv_per_rad_s;  // N / Nu / P levels of kv (duty per rad/s)
    float reference_period_s;        // Bezier task: 25 ms in the paper
    float fuzzy_period_s;            // fuzzy task: 10 ms in the paper
    float nominal_dt_s;              // PD period, used if dt_s is bad
  };

  static Config femur_defaults();
  static Config tibia_defaults();

  explicit PaperFuzzyPd(const Config& config) : config_(config) { reset(); }

  void configure(const Config& config) {
    config_ = config;
    reset();
  }
  const Config& config() const { return config_; }

  void reset() override;
  float update(const JointSample& sample, float dt_s) override;
  ControllerKind kind() const override { return ControllerKind::kPaper; }

  // The fuzzy task: reschedules kp, kv from the error and error rate of the
  // latest update(). Does nothing before the first update() since reset()
  // (no error seen yet: the gains stay at their Nu levels).
  void schedule_gains();
  // true: the gains change only in schedule_gains() (the device's fuzzy
  // task); false (default): update() also runs it on its own grid of
  // fuzzy_period_s. Survives reset() and configure().
  void set_external_schedule(bool external) { external_schedule_ = external; }
  bool external_schedule() const { return external_schedule_; }

  // The scheduled gains and the held reference, for telemetry and tests.
  float kp_per_rad() const { return kp_; }
  float kv_per_rad_s() const { return kv_; }
  float held_reference_deg() const { return held_reference_deg_; }

 private:
  Config config_;
  bool external_schedule_ = false;
  bool primed_ = false;
  float held_reference_deg_ = 0.0f;
  float since_reference_s_ = 0.0f;
  float since_fuzzy_s_ = 0.0f;
  float previous_error_rad_ = 0.0f;
  float last_error_rate_rad_s_ = 0.0f;
  float kp_ = 0.0f;
  float kv_ = 0.0f;
};

}  // namespace rehap::control
