// HAL implementations for the bare-metal bench images: every input is a
// volatile RAM variable the harness sets, every output is stored, so the
// compiler can neither fold the core's work away nor see through it.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hal/hardware.hpp"

namespace rehap::bench {

class BenchClock final : public hal::Clock {
 public:
  uint32_t now_us() const override { return now; }
  volatile uint32_t now = 0;
};

class BenchEncoders final : public hal::EncoderInput {
 public:
  int32_t count(hal::Link link) const override { return counts[static_cast<size_t>(link)]; }
  bool quadrature_error(hal::Link link) const override { return errors[static_cast<size_t>(link)]; }
  volatile int32_t counts[hal::kLinkCount] = {0, 0};
  volatile bool errors[hal::kLinkCount] = {false, false};
};

class BenchMotors final : public hal::MotorOutput {
 public:
  // Driving a link enables the bridge, as the Due port's set_duty does.
  void set_duty(hal::Link link, float duty) override {
    duties[static_cast<size_t>(link)] = duty;
    on = true;
  }
  void disable() override { on = false; }
  bool enabled() const override { return on; }
  volatile float duties[hal::kLinkCount] = {0.0f, 0.0f};
  volatile bool on = false;
};

// A byte link with two rings: `inbox` is what the host side (the harness)
// has put on the wire for the device, `outbox` what the device wrote, for
// the harness to decode. Both copy byte by byte, roughly the work of a real
// driver's buffer copy; a full outbox refuses the frame, as a stalled USB
// link would.
class BenchLink final : public hal::ByteLink {
 public:
  static constexpr size_t kRing = 1024;  // a power of two

  size_t read(uint8_t* out, size_t capacity) override {
    size_t n = 0;
    while (n < capacity && inbox_read != inbox_write) out[n++] = inbox[inbox_read++ % kRing];
    return n;
  }
  size_t write(const uint8_t* data, size_t length) override {
    if (length > kRing - (outbox_write - outbox_read)) return 0;
    for (size_t i = 0; i < length; ++i) outbox[outbox_write++ % kRing] = data[i];
    written += static_cast<uint32_t>(length);
    return length;
  }

  // Harness side (outside any measured window).
  void reset() {
    inbox_write = 0;
    inbox_read = 0;
    outbox_write = 0;
    outbox_read = 0;
  }
  bool push_inbox(const uint8_t* data, size_t length) {
    if (length > kRing - (inbox_write - inbox_read)) return false;
    for (size_t i = 0; i < length; ++i) inbox[inbox_write++ % kRing] = data[i];
    return true;
  }
  size_t take_outbox(uint8_t* out, size_t capacity) {
    size_t n = 0;
    while (n < capacity && outbox_read != outbox_write) out[n++] = outbox[outbox_read++ % kRing];
    return n;
  }

  uint8_t inbox[kRing] = {};
  volatile size_t inbox_write = 0;
  size_t inbox_read = 0;
  uint8_t outbox[kRing] = {};
  size_t outbox_write = 0;
  size_t outbox_read = 0;
  volatile uint32_t written = 0;
};

class BenchWatchdog final : public hal::Watchdog {
 public:
  void kick() override { kicks = kicks + 1u; }
  volatile uint32_t kicks = 0;
};

}  // namespace rehap::bench
