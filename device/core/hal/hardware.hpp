// The only doors between the portable core and the hardware. The Due port
// (ports/due) and the host port (ports/host, used by rehap-sim and the unit
// tests) implement these; nothing in core/ includes Arduino.h.
#pragma once

#include <cstddef>
#include <cstdint>

namespace rehap::hal {

enum class Link : uint8_t { kFemur = 0, kTibia = 1 };
constexpr size_t kLinkCount = 2;

// Monotonic microseconds since boot. Wraps after ~71 minutes: compare with
// unsigned subtraction only.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual uint32_t now_us() const = 0;
};

// Quadrature encoder counts per link, read from the hardware decoder (Due:
// TC0/TC2) or the plant model. Counts are joint angle after all gearing.
class EncoderInput {
 public:
  virtual ~EncoderInput() = default;
  virtual int32_t count(Link link) const = 0;
  // True once the decoder saw an impossible transition (quadrature error).
  virtual bool quadrature_error(Link link) const = 0;
};

// Signed duty per link in [-1, 1]; positive drives the angle up. disable()
// must reach the H-bridge enable line at once: it is the safety path.
class MotorOutput {
 public:
  virtual ~MotorOutput() = default;
  virtual void set_duty(Link link, float duty) = 0;
  virtual void disable() = 0;
  virtual bool enabled() const = 0;
};

// The byte stream to the host (Due: native USB SerialUSB; host: pty/TCP).
// Both calls must never block.
class ByteLink {
 public:
  virtual ~ByteLink() = default;
  // Copies up to `capacity` received bytes into `out`; returns how many.
  virtual size_t read(uint8_t* out, size_t capacity) = 0;
  // Queues bytes for sending; returns how many were accepted.
  virtual size_t write(const uint8_t* data, size_t length) = 0;
};

// Why the processor last came out of reset, as the port reads it (Due:
// RSTC->RSTC_SR RSTTYP). The encoders are incremental and count from 0 at
// reset: only after a power-on (the machine powered up at its parking pose)
// are the joint angles known; after any other reset the links may be
// anywhere, and unlock is refused until the host re-references them
// (set_position). FAULTS.md, "Position".
enum class ResetCause : uint8_t {
  kPowerOn = 0,   // general (power-on) reset, or backup reset
  kWatchdog = 1,
  kSoftware = 2,
  kUser = 3,      // NRST pin
  kUnknown = 4,
};
constexpr bool position_known_after(ResetCause cause) { return cause == ResetCause::kPowerOn; }

// The hardware watchdog: kicked only when every task met its deadline.
class Watchdog {
 public:
  virtual ~Watchdog() = default;
  virtual void kick() = 0;
};

}  // namespace rehap::hal
