// A whole device on the desk: the firmware core (Device) on the host port's
// fakes, a tiny plant closing the loop, and a HostClient at the other end
// of an in-memory link. Time is lockstep: advance_ms() moves the clock in
// small steps, polling the device and the plant at each, so runs are
// deterministic and much faster than real time.
#pragma once

#include <cstdint>

#include "device/device.hpp"
#include "host_client.hpp"
#include "host_port.hpp"

namespace rehap::host {

class HostRig {
 public:
  // Step of the lockstep clock: below the error task's 150 us period so no
  // release is ever skipped.
  static constexpr uint32_t kStepUs = 50;

  explicit HostRig(uint32_t boot_id = 0x1234abcdu);

  // Options go to the device before start(); the plant takes the same
  // encoder scale.
  void start(const device::DeviceOptions& options = device::DeviceOptions{});

  // Runs device, plant and (optionally) host heartbeats for `ms`.
  void advance_ms(uint32_t ms) { advance_us(ms * 1000u); }
  void advance_us(uint32_t us);
  // Runs until `done()` is true or `timeout_ms` passes; returns done().
  template <class Pred>
  bool run_until(Pred done, uint32_t timeout_ms) {
    for (uint32_t t = 0; t < timeout_ms * 1000u && !done(); t += kStepUs) advance_us(kStepUs);
    return done();
  }

  // Host heartbeats every 100 ms while true (the gateway's habit).
  bool heartbeats = true;

  // The reset the device came out of, given to it by start() (a real port
  // reads it from the hardware). Power-on: the joint angles are known.
  hal::ResetCause reset_cause = hal::ResetCause::kPowerOn;

  // Sends a sealed configure with these limits (both links the same range
  // unless changed) and returns its crc.
  uint32_t configure(float min_deg = 0.0f, float max_deg = 90.0f, float max_speed_deg_s = 10.0f,
                     float resistance_sensitivity = 0.5f,
                     protocol::Controller controller = protocol::Controller::kRehap);
  // configure + unlock, then waits until IDLE.
  bool configure_and_unlock(float min_deg = 0.0f, float max_deg = 90.0f,
                            float max_speed_deg_s = 10.0f, float resistance_sensitivity = 0.5f,
                            protocol::Controller controller = protocol::Controller::kRehap);
  // Queues a segment that starts where the last one sent ends (or, after
  // sync_anchor(), at the angle the device holds).
  void queue_move(uint32_t id, uint32_t duration_ms, float femur_end_deg, float tibia_end_deg);
  // Takes the device's held reference as the next segment's start, as a
  // host does from the state report.
  void sync_anchor();
  float anchor_deg(hal::Link link) const { return anchor_deg_[static_cast<uint8_t>(link)]; }

  ManualClock clock;
  FakeEncoder encoder;
  FakeMotor motor{&clock};
  MemoryLinkPair wire;
  FakeWatchdog watchdog{&clock};
  IntegratorPlant plant{motor, encoder};
  device::Device device;
  HostClient host;

 private:
  uint32_t last_heartbeat_us_ = 0;
  float anchor_deg_[hal::kLinkCount] = {0.0f, 0.0f};
};

}  // namespace rehap::host
