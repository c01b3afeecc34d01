// rehap-sim's console mode: the machine in real time behind a serial line
// the gateway can open (a pseudo-terminal or a TCP socket for pyserial's
// socket:// URL); one process may serve several independent devices from
// one loop (--devices N). See README.md, "Time".
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "fault_schedule.hpp"
#include "plant_params.hpp"

namespace rehap::sim {

struct RealtimeOptions {
  bool pty = false;
  bool tcp = false;
  std::string tcp_host = "127.0.0.1";
  uint16_t tcp_port = 0;  // 0: a free port per device, printed; else device i listens on tcp_port + i
  size_t devices = 1;     // independent devices, each on its own pty or TCP listener
  uint32_t boot_id = 0;   // device i (from 0): boot_id + i
  uint64_t seed = 1;      // device i: seed + i (its own noise)
  double speed = 1.0;        // sim seconds per wall second
  double noise_rate = 0.0;   // serial noise per byte, both directions, every device
  double noise_drop_fraction = 0.5;
  double duration_s = 0.0;   // 0: until SIGINT/SIGTERM
  std::vector<FaultInjection> faults;  // --faults FILE: by simulated time, every device its own copy
                                       // (the command line takes it with one device only)
};

// Runs until a signal (or duration_s); returns the exit code.
int run_realtime(const PlantParams& params, const RealtimeOptions& options);

}  // namespace rehap::sim
