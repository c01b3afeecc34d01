// The Arduino Due's hardware behind the core's hal interfaces (hal/hardware.hpp).
// Thin on purpose: every policy (limits, faults, timing) is in the core.
//
//   Clock        micros() (SysTick, 1 us, wraps after 71 min as hal::Clock says)
//   EncoderInput hardware quadrature decoders: TC0 = femur (TIOA0/TIOB0 on
//                D2/D13), TC2 = tibia (TIOA6/TIOB6 on D5/D4); channel 0 of
//                each block counts position in 32 bits, the QERR flag latches
//                an impossible transition (both phases changed at once)
//   MotorOutput  20 kHz PWM from the PWM controller (femur PWML4 on D9,
//                tibia PWML5 on D8), a direction pin per bridge (D22, D23) and
//                one enable pin for both bridges (D24, active high)
//   ByteLink     native USB SerialUSB (the port beside the power jack);
//                never blocks: a frame is written whole if it fits the
//                endpoint's free space, else dropped and counted
//   E-stop       a hardware input (D25, active low with a pull-up: a pressed
//                mushroom or a cut wire reads high and stops)
//   Refresh      TC3 at 1 kHz: drops the bridge enable when set_duty() was
//                not called for 2 PD periods (5 ms), whatever the main loop
//                or SysTick does
//   Watchdog     the SAM3X WDT; its mode register can be written once after
//                reset, so watchdogSetup() (due_watchdog_setup) writes it once
//
// Safety at boot: the SAM3X's PIO lines come out of reset as inputs with
// pull-ups, which a bridge enable input could read as "on". The board must
// have a pull-down on the enable line (10 kOhm); the firmware drives it low
// and the PWM duties to 0 in the earliest hook the Arduino core offers:
// watchdogSetup(), the first call of the core's main(), before init() (PIO
// outputs can be driven before init() enables the PIO input clocks).
// Never pinMode(OUTPUT) here: on the SAM core it enables the driver with the
// line HIGH (PIO_OUTPUT_1) before the digitalWrite(LOW), a pulse on the
// enable and direction lines. safe_outputs() writes the level low first and
// then enables the driver (PIO_Configure with PIO_OUTPUT_0), the PWM pins
// included (held low as GPIO until DueMotors::begin() hands them to the PWM
// controller).
#pragma once

#include <Arduino.h>

#include "hal/hardware.hpp"

namespace rehap::due {

// Pins, in one place (see the port's README for the wiring table).
constexpr uint32_t kFemurDirectionPin = 22;
constexpr uint32_t kTibiaDirectionPin = 23;
constexpr uint32_t kBridgeEnablePin = 24;
constexpr uint32_t kFemurPwmPin = 9;
constexpr uint32_t kTibiaPwmPin = 8;
// Hardware e-stop: normally-closed contact to GND, internal pull-up. Low =
// run; high (pressed, or the wire cut) = emergency stop.
constexpr uint32_t kEstopPin = 25;
// Motor refresh: the core calls set_duty() every PD period (2.5 ms) while it
// drives; the refresh timer drops the enable after this many 1 ms ticks.
constexpr uint32_t kRefreshTimeoutTicks = 5;  // 2 PD periods
constexpr uint32_t kPwmPeriodCounts = 4200;  // MCK 84 MHz / 4200 = 20 kHz

// Drives the bridge enable low, direction pins low and both duties to 0.
// Safe to call at any time, from any state, more than once: the pins are
// configured (low before the driver is enabled) on the first call only.
void safe_outputs();

// Why the processor last reset (RSTC->RSTC_SR RSTTYP): general / backup ->
// power-on; watchdog, software, user (NRST) as such.
hal::ResetCause reset_cause();

// The hardware e-stop input: pull-up, interrupt on the rising edge (the
// interrupt cuts the bridge enable at once and latches estop_requested()).
void estop_begin();
// True while the input reads "stop", or since its interrupt fired.
bool estop_requested();

// Starts TC3 at 1 kHz for the motor refresh timeout (after DueMotors::begin).
void refresh_timer_begin();

// Writes the WDT mode register (once per reset): reset after timeout_ms
// without a kick, halted while a debugger holds the core.
void watchdog_setup(uint32_t timeout_ms);

// A boot id that differs on every reset (the SAM3X's TRNG).
uint32_t random_boot_id();

class DueClock final : public hal::Clock {
 public:
  uint32_t now_us() const override { return micros(); }
};

class DueEncoders final : public hal::EncoderInput {
 public:
  void begin();
  int32_t count(hal::Link link) const override;
  bool quadrature_error(hal::Link link) const override;
  // From the TC0 / TC6 interrupt handlers.
  void on_interrupt(hal::Link link);

 private:
  void poll_error_flag(hal::Link link) const;
  mutable volatile bool error_[hal::kLinkCount] = {false, false};
};

class DueMotors final : public hal::MotorOutput {
 public:
  void begin();
  void set_duty(hal::Link link, float duty) override;
  void disable() override;
  bool enabled() const override { return enabled_ && !cut_; }

  // From interrupts (refresh timer, e-stop): enable line low at once, and
  // stays low (set_duty() will not raise it) until the core's disable().
  void cut_from_interrupt();
  // The refresh timer's 1 kHz tick.
  void on_refresh_tick();
  uint32_t refresh_timeouts() const { return refresh_timeouts_; }

 private:
  volatile bool enabled_ = false;
  volatile bool cut_ = false;
  volatile uint32_t ticks_since_refresh_ = 0;
  volatile uint32_t refresh_timeouts_ = 0;
};

class DueSerialLink final : public hal::ByteLink {
 public:
  size_t read(uint8_t* out, size_t capacity) override;
  // Whole frames or nothing: never waits for the USB bank to drain.
  size_t write(const uint8_t* data, size_t length) override;
  uint32_t dropped_writes() const { return dropped_writes_; }

 private:
  uint32_t dropped_writes_ = 0;
};

class DueWatchdog final : public hal::Watchdog {
 public:
  void kick() override;
};

extern DueEncoders encoders;
extern DueMotors motors;

}  // namespace rehap::due
