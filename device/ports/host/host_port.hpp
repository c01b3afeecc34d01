// The host port: the hal interfaces implemented in memory, for the unit
// tests and for rehap-sim. Nothing here touches real hardware or the
// network; time only moves when the test or the simulator moves it, which
// makes every run deterministic and as fast as the CPU allows (lockstep
// time, as ArduPilot's SITL does).
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>

#include "hal/hardware.hpp"

namespace rehap::host {

// A clock that stands still until advanced.
class ManualClock final : public hal::Clock {
 public:
  uint32_t now_us() const override { return now_us_; }
  void set_us(uint32_t now_us) { now_us_ = now_us; }
  void advance_us(uint32_t delta_us) { now_us_ += delta_us; }

 private:
  uint32_t now_us_ = 0;
};

// Encoder counts set from outside (by a plant model or a test).
class FakeEncoder final : public hal::EncoderInput {
 public:
  int32_t count(hal::Link link) const override { return count_[index(link)]; }
  bool quadrature_error(hal::Link link) const override { return error_[index(link)]; }

  void set_count(hal::Link link, int32_t count) { count_[index(link)] = count; }
  void set_quadrature_error(hal::Link link, bool error) { error_[index(link)] = error; }
  // Freezes the count (a stuck or unplugged encoder): set_count is ignored.
  void set_stuck(hal::Link link, bool stuck) { stuck_[index(link)] = stuck; }
  void feed_count(hal::Link link, int32_t count) {
    if (!stuck_[index(link)]) count_[index(link)] = count;
  }

 private:
  static size_t index(hal::Link link) { return static_cast<size_t>(link); }
  int32_t count_[hal::kLinkCount] = {0, 0};
  bool error_[hal::kLinkCount] = {false, false};
  bool stuck_[hal::kLinkCount] = {false, false};
};

// Records what the core asks of the H-bridges. set_duty drives (and enables)
// a bridge; disable() drops both enables and zeroes the duty, as the Due's
// enable line does. The time of the latest disable is kept when a clock is
// given, so tests can measure "motors cut within one PD period".
class FakeMotor final : public hal::MotorOutput {
 public:
  explicit FakeMotor(const hal::Clock* clock = nullptr) : clock_(clock) {}

  void set_duty(hal::Link link, float duty) override;
  void disable() override;
  bool enabled() const override { return enabled_; }

  float duty(hal::Link link) const { return duty_[static_cast<size_t>(link)]; }
  uint32_t disable_calls() const { return disable_calls_; }
  uint32_t set_duty_calls() const { return set_duty_calls_; }
  // Time of the first disable() after the motors were last driven.
  uint32_t disabled_at_us() const { return disabled_at_us_; }

 private:
  const hal::Clock* clock_;
  bool enabled_ = false;
  float duty_[hal::kLinkCount] = {0.0f, 0.0f};
  uint32_t disable_calls_ = 0;
  uint32_t set_duty_calls_ = 0;
  uint32_t disabled_at_us_ = 0;
};

// Counts kicks; a test can tell when the core stopped kicking.
class FakeWatchdog final : public hal::Watchdog {
 public:
  explicit FakeWatchdog(const hal::Clock* clock = nullptr) : clock_(clock) {}
  void kick() override;
  uint32_t kicks() const { return kicks_; }
  uint32_t last_kick_us() const { return last_kick_us_; }

 private:
  const hal::Clock* clock_;
  uint32_t kicks_ = 0;
  uint32_t last_kick_us_ = 0;
};

// Two ends of an in-memory byte stream, like a serial cable: what one end
// writes the other reads. Each direction holds at most `capacity` bytes;
// write() accepts what fits (a full USB buffer), read() never blocks.
class MemoryLinkPair {
 public:
  class End final : public hal::ByteLink {
   public:
    size_t read(uint8_t* out, size_t capacity) override;
    size_t write(const uint8_t* data, size_t length) override;
    // Bytes waiting to be read at this end.
    size_t pending() const { return rx_->size(); }

   private:
    friend class MemoryLinkPair;
    std::deque<uint8_t>* rx_ = nullptr;
    std::deque<uint8_t>* tx_ = nullptr;
    size_t capacity_ = 0;
  };

  explicit MemoryLinkPair(size_t capacity = 4096);
  MemoryLinkPair(const MemoryLinkPair&) = delete;
  MemoryLinkPair& operator=(const MemoryLinkPair&) = delete;

  End& device() { return device_; }
  End& host() { return host_; }

 private:
  std::deque<uint8_t> to_device_;
  std::deque<uint8_t> to_host_;
  End device_;
  End host_;
};

// The smallest plant that closes the loop: each link's angle integrates a
// speed proportional to the duty beyond the H-bridge dead zone,
// (|duty| - dead_zone) / (1 - dead_zone) x no-load speed (no inertia, no
// gravity: a worm gear's ideal), quantised to encoder counts. Enough for
// end-to-end tests of the firmware; rehap-sim has the physics.
class IntegratorPlant {
 public:
  struct Link {
    float angle_deg = 0.0f;
    float no_load_speed_deg_s = 37.5f;  // |duty| = 1 gives this speed
    float dead_zone_duty = 0.08f;
    float counts_per_deg = 10.0f;
    float zero_offset_deg = 0.0f;  // angle at count 0
    // A test's patient pushing on the link (deg/s of the drive it takes
    // away when it opposes the motion). Through a worm gear it can slow or
    // stall the drive, never speed it up or reverse it.
    float disturbance_deg_s = 0.0f;
  };

  IntegratorPlant(const FakeMotor& motor, FakeEncoder& encoder) : motor_(motor), encoder_(encoder) {}

  Link& link(hal::Link which) { return links_[static_cast<size_t>(which)]; }
  // Advances the plant by dt and writes the new counts to the encoder.
  void step(float dt_s);
  // Writes the counts for the current angles without moving.
  void publish();

 private:
  const FakeMotor& motor_;
  FakeEncoder& encoder_;
  Link links_[hal::kLinkCount];
};

}  // namespace rehap::host
