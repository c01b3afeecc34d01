// rehap-sim's machine: the unchanged firmware core (rehap::Device) on the
// plant (leg, links, motors), in lockstep time.
//
//   SimRig rig(params, boot_id, seed);   // plant + device, not started
//   rig.start();                         // Device::start: LOCKED, tasks on
//   rig.run_until_us(t);                 // device and plant advance together
//   rig.host_link();                     // the host's end of the serial line
//
// Time. A ManualClock is the device's only clock. run_until_us() moves it
// from one task release to the next (Device::tasks().us_until_next_release),
// never past a caller's event, so every task runs exactly at its release:
// lockstep with the schedule, no deadline is ever missed by the simulator
// and a run is deterministic. The plant is advanced lazily to the clock
// whenever the device reads an encoder or writes a motor, so it sees exactly
// the duty the firmware wrote for exactly as long as it was applied.
//
// The serial line is a MemoryLinkPair behind a NoisyLink (bytes corrupted or
// dropped at a rate, each direction, from the seeded generator). The plant's
// fault hooks are reachable through plant(); two faults live here because
// they are wiring, not physics: a reversed motor (swapped leads) and a
// bridge stuck at a duty (a shorted driver that ignores the command while
// the enable line is on).
#pragma once

#include <cstdint>
#include <memory>
#include <cstdlib>
#include <random>

#include "device/device.hpp"
#include "hal/hardware.hpp"
#include "host_port.hpp"
#include "plant.hpp"
#include "protocol/frame.hpp"

namespace rehap::sim {

// Bytes through a link, corrupted (one random bit flipped... or a random
// byte) or dropped at a per-byte rate, in each direction separately.
class NoisyLink final : public hal::ByteLink {
 public:
  NoisyLink(hal::ByteLink& inner, uint64_t seed)
      : inner_(inner), rx_rng_(seed), tx_rng_(seed ^ 0x9E3779B97F4A7C15ull),
        debug_(std::getenv("REHAP_SIM_DEBUG_RX") != nullptr) {}

  struct Rates {
    double corrupt = 0.0;  // per byte: replaced by a random different byte
    double drop = 0.0;     // per byte: lost
  };
  void set_rx(const Rates& r) { rx_ = r; }  // towards the device
  void set_tx(const Rates& r) { tx_ = r; }  // towards the host
  bool quiet() const { return rx_.corrupt <= 0 && rx_.drop <= 0 && tx_.corrupt <= 0 && tx_.drop <= 0; }

  size_t read(uint8_t* out, size_t capacity) override;
  size_t write(const uint8_t* data, size_t length) override;

  uint64_t corrupted() const { return corrupted_; }
  uint64_t dropped() const { return dropped_; }

 private:
  // Applies the rates in place with that direction's generator; returns the bytes kept.
  size_t mangle(uint8_t* data, size_t length, const Rates& r, std::mt19937_64& rng);

  hal::ByteLink& inner_;
  // One generator per direction: which of the host's bytes are hit depends
  // on the seed and on how many the host sent, not on how its writes
  // interleave with the device's reports (a timing change in the gateway
  // must not change how noisy its line was).
  std::mt19937_64 rx_rng_;
  std::mt19937_64 tx_rng_;
  Rates rx_;
  Rates tx_;
  uint64_t corrupted_ = 0;
  uint64_t dropped_ = 0;
  bool debug_ = false;
  protocol::FrameDecoder debug_decoder_;
};

class SimRig {
 public:
  // The Device's encoder scale is taken from the plant. The offset puts the
  // angle at the centre of the count's cell (the plant's count is the floor
  // of the true angle): the unbiased estimate, within half a count.
  SimRig(const PlantParams& params, uint32_t boot_id, uint64_t seed);
  SimRig(const SimRig&) = delete;
  SimRig& operator=(const SimRig&) = delete;

  // Device options as the sim uses them (encoder scale from the plant).
  device::DeviceOptions options() const;
  void start();
  void start(const device::DeviceOptions& options);

  // Advances device and plant to `t_us` (sim time since power-up).
  void run_until_us(uint64_t t_us);
  uint64_t now_us() const { return now_us_; }
  double now_s() const { return static_cast<double>(now_us_) * 1e-6; }
  // Steps taken (device polls), for the speed figure.
  uint64_t polls() const { return polls_; }

  // The plant, advanced to the clock.
  Plant& plant() {
    sync_plant();
    return plant_;
  }
  device::Device& device() { return *device_; }
  const device::Device& device() const { return *device_; }
  hal::ByteLink& host_link() { return wire_.host(); }
  NoisyLink& noise() { return noisy_; }
  // Local e-stop and motors off (SIGINT, end of a run).
  void shut_down();

  // Wiring faults (see the top of the file).
  void set_motor_reversed(hal::Link link, bool reversed) { reversed_[index(link)] = reversed; apply_duty(link); }
  void set_bridge_stuck(hal::Link link, bool stuck, double duty = 1.0) {
    stuck_[index(link)] = stuck;
    stuck_duty_[index(link)] = duty;
    apply_duty(link);
  }

  // What the firmware last commanded (after its own clamp), and whether the
  // bridges are enabled.
  float commanded_duty(hal::Link link) const { return commanded_[index(link)]; }
  bool bridges_enabled() const { return enabled_; }

 private:
  static size_t index(hal::Link link) { return static_cast<size_t>(link); }

  // The firmware's doors, syncing the plant first.
  class Motors final : public hal::MotorOutput {
   public:
    explicit Motors(SimRig& rig) : rig_(rig) {}
    void set_duty(hal::Link link, float duty) override;
    void disable() override;
    bool enabled() const override { return rig_.enabled_; }

   private:
    SimRig& rig_;
  };
  class Encoders final : public hal::EncoderInput {
   public:
    explicit Encoders(SimRig& rig) : rig_(rig) {}
    int32_t count(hal::Link link) const override;
    bool quadrature_error(hal::Link link) const override;

   private:
    SimRig& rig_;
  };

  void sync_plant();
  void apply_duty(hal::Link link);

  Plant plant_;
  host::ManualClock clock_;
  host::FakeWatchdog watchdog_{&clock_};
  host::MemoryLinkPair wire_{8192};
  NoisyLink noisy_;
  Motors motors_{*this};
  Encoders encoders_{*this};
  std::unique_ptr<device::Device> device_;

  uint64_t now_us_ = 0;
  uint64_t plant_us_ = 0;
  uint64_t polls_ = 0;
  bool enabled_ = false;
  float commanded_[hal::kLinkCount] = {0.0f, 0.0f};
  bool reversed_[hal::kLinkCount] = {false, false};
  bool stuck_[hal::kLinkCount] = {false, false};
  double stuck_duty_[hal::kLinkCount] = {0.0, 0.0};
};

}  // namespace rehap::sim
