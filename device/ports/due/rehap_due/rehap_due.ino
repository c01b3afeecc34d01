// Rehap firmware for the Arduino Due: the portable core (device/core) on
// the Due's hardware (due_hal.h). Everything the device does is in
// rehap::device::Device; this sketch only wires it up.
//
// Build and flash: see ../README.md (arduino-cli, arduino:sam:arduino_due_x,
// the native USB port; never open that port at 1200 baud: it erases the
// board).
#include <new>

#include "due_hal.h"

#include "device/device.hpp"

namespace {

rehap::due::DueClock clock_;
rehap::due::DueSerialLink link_;
rehap::due::DueWatchdog watchdog_;

// Constructed in setup(), once the hardware is up: a static object's
// constructor would run before the Arduino core has set the clocks.
alignas(rehap::device::Device) uint8_t device_storage_[sizeof(rehap::device::Device)];
rehap::device::Device* device_ = nullptr;

// Short: with the kick rule (once per clean 2.5 ms PD period) a hung or
// missing loop resets the board within 50 ms (the WDT counts 1/256 s ticks:
// 12 ticks, ~47 ms). setup() kicks between its slower steps.
constexpr uint32_t kWatchdogTimeoutMs = 50;

// This machine's encoders, after all gearing: measure them on the machine
// (drive a link through a known angle, read the counts) and enter them
// here. The links must be at their parking pose at power-up: the decoders
// count from 0 there.
rehap::device::DeviceOptions machine_options() {
  rehap::device::DeviceOptions options;
  options.calibration[0].counts_per_deg = 10.0f;  // femur: EDIT for the machine
  options.calibration[0].zero_offset_deg = 0.0f;
  options.calibration[1].counts_per_deg = 10.0f;  // tibia: EDIT for the machine
  options.calibration[1].zero_offset_deg = 0.0f;
  return options;
}

}  // namespace

// The first thing the Arduino core's main() calls, before init() and
// setup(): outputs safe, then the watchdog mode register, written this once.
void watchdogSetup() {
  rehap::due::safe_outputs();
  rehap::due::watchdog_setup(kWatchdogTimeoutMs);
}

void setup() {
  rehap::due::safe_outputs();
  watchdog_.kick();
  rehap::due::motors.begin();  // PWM running at 0 duty, bridges disabled
  rehap::due::refresh_timer_begin();
  rehap::due::encoders.begin();
  rehap::due::estop_begin();
  SerialUSB.begin(0);  // native USB: the rate is ignored
  watchdog_.kick();
  device_ = new (device_storage_) rehap::device::Device(clock_, rehap::due::encoders, rehap::due::motors, link_,
                                                        watchdog_, rehap::due::random_boot_id());
  if (!device_->set_options(machine_options())) {
    // Invalid options keep the defaults; the device still boots LOCKED
    // with the motors off, and identify tells the host which firmware it is.
  }
  // Only a power-on reset leaves the links at the parking pose the encoders
  // count from; after any other the host must re-reference (set_position).
  device_->set_reset_cause(rehap::due::reset_cause());
  device_->start();  // motors off, LOCKED, tasks running
  watchdog_.kick();
}

void loop() {
  // The hardware e-stop: its interrupt has already cut the bridges; the
  // core's e-stop fault follows here, in the main context (the core is
  // single-threaded). Held or cut, it faults again on every pass, so a
  // clear-fault cannot release it.
  if (rehap::due::estop_requested()) device_->emergency_stop();
  // The task table decides what runs; the device kicks the watchdog only
  // after a clean PD period.
  device_->poll();
}
