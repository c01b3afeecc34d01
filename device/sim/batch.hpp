// rehap-sim's batch mode: one scenario, lockstep, as fast as the CPU allows,
// one JSON object of tracking figures out (device/sim/README.md, "Batch").
//
// The device is driven exactly as the gateway drives it, through the real
// protocol on the (optionally noisy) in-memory serial line: identify,
// configure, unlock, then the segments streamed under credit flow control,
// with HostSender's retransmission, and heartbeats every 100 ms. The figures
// compare the device's reference with the plant's true angle.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fault_schedule.hpp"
#include "plant_params.hpp"

namespace rehap::sim {

struct ScenarioSegment {
  uint32_t duration_ms = 0;
  float femur_start_deg = 0.0f;
  float femur_end_deg = 0.0f;
  float tibia_start_deg = 0.0f;
  float tibia_end_deg = 0.0f;
};


struct LinkLimitsSpec {
  float min_deg;
  float max_deg;
  float max_speed_deg_s;
};

struct Scenario {
  std::string name;
  std::vector<ScenarioSegment> segments;
  double start_femur_deg = 0.0;
  double start_tibia_deg = 0.0;
  bool have_start = false;
  double height_m = 1.75;
  double weight_kg = 75.0;
  std::string controller = "rehap";
  std::map<std::string, double> plant_overrides;
  std::string plant_file;  // empty: the compiled defaults
  LinkLimitsSpec femur_limits{-5.0f, 115.0f, 30.0f};
  LinkLimitsSpec tibia_limits{-10.0f, 135.0f, 30.0f};
  float resistance_sensitivity = 0.0f;  // off: tracking runs measure the controller
  std::vector<FaultInjection> faults;
  uint64_t seed = 1;
  uint32_t boot_id = 0x51a0b007u;
  double settle_s = 1.0;  // steady-state error: this long after a move ends
  double tail_s = 1.2;    // run on after the last segment (>= settle_s)
  double max_sim_s = 0.0; // 0: the segments' duration + 60 s
  double sample_s = 0.001;
  bool send_segments = true;
  // Supervisor thresholds by SafetyConfig name (README.md, "safety"): for
  // benchmarks that must watch a controller past what the firmware would
  // allow (the paper's controller lags beyond our following-error window).
  std::map<std::string, double> safety_overrides;
};

// Parses a scenario. Throws std::runtime_error naming the problem. A
// scenario with "routine" but no "segments" is refused: the routine
// language is compiled by device/sim/run_batch.py (rehap_routines).
Scenario parse_scenario(const nlohmann::json& j);

struct BatchOptions {
  std::string csv_path;  // empty: no time series
  std::string plant_file_override;
  std::map<std::string, double> extra_overrides;
  bool have_seed = false;
  uint64_t seed = 0;
};

// Runs a scenario; returns the result object (README.md, "Batch output").
nlohmann::json run_batch(const Scenario& scenario, const BatchOptions& options = BatchOptions{});

// Plant parameters for a scenario (file, overrides, patient).
PlantParams scenario_plant(const Scenario& scenario, const BatchOptions& options);

}  // namespace rehap::sim
