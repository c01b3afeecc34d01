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
  void set_duty(hal::Link link, float duty) override { duties[static_cast<size_t>(link)] = duty; }
  void disable() override { on = false; }
  bool enabled() const override { return on; }
  volatile float duties[hal::kLinkCount] = {0.0f, 0.0f};
  volatile bool on = false;
};

// Swallows what is written and offers what `inbox` holds.
class BenchLink final : public hal::ByteLink {
 public:
  size_t read(uint8_t* out, size_t capacity) override {
    size_t n = 0;
    while (n < capacity && inbox_read < inbox_length) out[n++] = inbox[inbox_read++];
    return n;
  }
  size_t write(const uint8_t* data, size_t length) override {
    for (size_t i = 0; i < length; ++i) last_byte = data[i];
    written += static_cast<uint32_t>(length);
    return length;
  }
  uint8_t inbox[256] = {};
  volatile size_t inbox_length = 0;
  size_t inbox_read = 0;
  volatile uint8_t last_byte = 0;
  volatile uint32_t written = 0;
};

class BenchWatchdog final : public hal::Watchdog {
 public:
  void kick() override { kicks = kicks + 1u; }
  volatile uint32_t kicks = 0;
};

}  // namespace rehap::bench
