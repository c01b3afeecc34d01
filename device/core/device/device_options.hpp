// What a port tells the Device about its machine before start(): encoder
// scale, task periods, safety thresholds, motion timing. The per-run
// settings (the patient's limits, the controller, the resistance
// sensitivity) come from the host's configure message instead; nothing here
// can widen the hard envelope.
#pragma once

#include <cstdint>

#include "device/motion_executor.hpp"
#include "device/resistance.hpp"
#include "hal/hardware.hpp"
#include "safety/supervisor.hpp"

namespace rehap::device {

// Joint angle from encoder counts: angle_deg = zero_offset_deg + count /
// counts_per_deg. A negative counts_per_deg flips the direction. The
// encoders are incremental: count 0 is where the links were at power-up,
// so the machine must power up at its parking pose (zero_offset_deg), and
// a reset while moving loses the position (as grbl warns).
struct LinkCalibration {
  float counts_per_deg = 10.0f;
  float zero_offset_deg = 0.0f;
};

struct DeviceOptions {
  LinkCalibration calibration[hal::kLinkCount];

  // Task table (the paper's Table 6, comm far faster). The error task
  // latches the encoder counts; the PD task runs trajectory, controllers,
  // resistance and safety checks and drives the motors; the trajectory task
  // sequences the job (next segment, end of run, cancel, hold reached); the
  // comm task reads the link, acts on commands and sends reports, events and
  // heartbeats. The fuzzy task (priority 3, between PD and trajectory)
  // reschedules the "paper" controller's gains from the latest error and
  // error rate of each link; with the "rehap" controller it returns at once.
  //
  // The error task runs once per PD period by default, not at the paper's
  // 150 us (Table 6; still selectable: error_period_us = kPaperErrorPeriodUs).
  // Why: on the Due the quadrature decoders (TC0/TC2) count every edge in
  // hardware, so nothing is lost between samples; the task's one consumer,
  // the PD task, takes its own fresh sample at its start, and the comm task
  // (commands, reports) and the e-stop paths latch the counts themselves
  // when they run. At 150 us it is released
  // 6,667 times a second, and the task table's bookkeeping for those
  // releases alone costs ~1.3 M instructions a second, about 3 % of the
  // 84 MHz CPU (bench/firmware_cycles/README.md), for no control benefit.
  static constexpr uint32_t kPaperErrorPeriodUs = 150;
  uint32_t error_period_us = 2500;
  uint32_t pd_period_us = 2500;
  uint32_t fuzzy_period_us = 10000;
  uint32_t trajectory_period_us = 25000;
  uint32_t comm_period_us = 2000;

  // State reports (SetReportRate changes it at run time; 0 stops them; at
  // most the PD rate).
  uint16_t report_rate_hz = 100;
  // Speed estimate: angle difference over this window (a few PD periods:
  // one encoder count per PD period would otherwise read as tens of deg/s).
  // At most Device::kVelocitySamples - 1 PD periods.
  uint32_t velocity_window_us = 20000;

  safety::SafetyConfig safety;
  MotionTiming motion;
  // Base resistance thresholds; configure's sensitivity scales them.
  ResistanceConfig resistance;

  // Reported by identify; at most 31 characters are sent.
  const char* firmware_version = "rehap-core 0.1.0";

  bool valid() const;
};

}  // namespace rehap::device
