// Fault injections scheduled by simulated time, the same in batch and in
// real time (README.md, "Fault injection" lists every type and its fields).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "sim_rig.hpp"

namespace rehap::sim {

// A scheduled injection.
struct FaultInjection {
  std::string type;
  double at_s = 0.0;
  double until_s = -1.0;  // < 0: for good
  int link = -1;          // 0 femur ("a"), 1 tibia ("b"); -1 where none applies
  nlohmann::json params;  // the rest of the entry
};

// Parses a JSON array of injections; throws std::runtime_error naming the
// entry and what is wrong with it. `host_side` false (real time): types that
// act on the batch simulator's own host (host_silence) are refused, since
// there the host is a real program.
std::vector<FaultInjection> parse_fault_schedule(const nlohmann::json& entries, bool host_side);

// Applies what is due at simulated time t and removes what has ended.
class FaultSchedule {
 public:
  explicit FaultSchedule(std::vector<FaultInjection> faults);

  // True while a host_silence injection is on (batch: the host sends nothing).
  bool host_silent() const { return host_silent_; }
  // Every injection applied so far: {type, link, at_s}.
  const nlohmann::json& log() const { return log_; }
  const std::vector<FaultInjection>& faults() const { return faults_; }

  void step(SimRig& rig, double t);

 private:
  void apply(SimRig& rig, const FaultInjection& f, bool on);

  std::vector<FaultInjection> faults_;
  std::vector<bool> applied_;
  std::vector<bool> removed_;
  bool host_silent_ = false;
  nlohmann::json log_ = nlohmann::json::array();
};

}  // namespace rehap::sim
