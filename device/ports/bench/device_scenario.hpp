// The whole rehap::device::Device on the bench HAL, with the host and the
// leg simulated inside the image, for bench/firmware_cycles/.
//
//   host (BenchHost)   encodes real host -> device frames (configure,
//                      unlock, queue_segment, host heartbeats every 100 ms)
//                      into the BenchLink inbox, and decodes every frame
//                      the device wrote (acks, state reports, heartbeats,
//                      events) to check the run went as intended;
//   plant (BenchPlant) each link integrates a speed proportional to its
//                      duty beyond a dead zone, through a worm gear (no
//                      back-driving), quantised to encoder counts: the same
//                      model as the host port's IntegratorPlant, in float;
//   job                configure (a controller, limits 0..90 deg at
//                      10 deg/s, resistance sensitivity 0.2, no patient
//                      mass: the plant has no gravity), unlock, then both
//                      links moving back and forth on 10 s segments, the
//                      queue kept four segments deep.
//
// Only Device::poll() is measured; the host and the plant run between
// polls. Time is the harness's: step() jumps the clock to the device's next
// task release (never idling), so every poll does real work.
//
// Portable C++ (no heap): it also builds natively, so the scenario itself
// can be checked on a PC before it is measured.
#pragma once

#include <cstddef>
#include <cstdint>

#include "bench_hal.hpp"
#include "device/device.hpp"
#include "protocol/frame.hpp"
#include "protocol/messages.hpp"

namespace rehap::bench {

// Decodes what the device sent; encodes what the host sends.
class BenchHost {
 public:
  explicit BenchHost(BenchLink& link) : link_(link) {}

  template <class M>
  bool send(const M& message) {
    uint8_t frame[protocol::kMaxFrameBytes];
    const size_t n = protocol::encode_frame_for(seq_, message, frame, sizeof frame);
    if (n == 0 || !link_.push_inbox(frame, n)) return false;
    ++seq_;
    return true;
  }

  // Reads and decodes everything the device has written.
  void drain() {
    uint8_t chunk[64];
    for (size_t n = link_.take_outbox(chunk, sizeof chunk); n > 0; n = link_.take_outbox(chunk, sizeof chunk)) {
      for (size_t i = 0; i < n; ++i) {
        for (auto r = decoder_.push(chunk[i]); r != protocol::FrameDecoder::Result::kNeedMore;
             r = decoder_.poll()) {
          if (r == protocol::FrameDecoder::Result::kError) {
            ++bad_frames;
            continue;
          }
          on_frame(decoder_.frame());
        }
      }
    }
  }

  uint32_t acks = 0, naks = 0, reports = 0, heartbeats = 0, bad_frames = 0;
  uint32_t faults = 0, rejected = 0, resistances = 0, completed = 0;
  protocol::StateReport last_report;
  protocol::CommandRejected last_rejected;

 private:
  void on_frame(const protocol::FrameView& f) {
    const uint8_t type = protocol::payload_type(f.payload, f.payload_length);
    using protocol::MessageType;
    switch (static_cast<MessageType>(type)) {
      case MessageType::kAck: ++acks; break;
      case MessageType::kNak: ++naks; break;
      case MessageType::kDeviceHeartbeat: ++heartbeats; break;
      case MessageType::kFaultRaised: ++faults; break;
      case MessageType::kCommandRejected:
        ++rejected;
        protocol::decode_payload(f.payload, f.payload_length, last_rejected);
        break;
      case MessageType::kResistanceDetected: ++resistances; break;
      case MessageType::kSegmentCompleted: ++completed; break;
      case MessageType::kStateReport:
        if (protocol::decode_payload(f.payload, f.payload_length, last_report)) ++reports;
        break;
      default: break;
    }
  }

  BenchLink& link_;
  protocol::FrameDecoder decoder_;
  uint8_t seq_ = 0;
};

// The host port's IntegratorPlant, in float, on the bench HAL.
class BenchPlant {
 public:
  static constexpr float kDeadZoneDuty = 0.08f;

  BenchPlant(const BenchMotors& motors, BenchEncoders& encoders) : motors_(motors), encoders_(encoders) {}

  void set(uint8_t link, float angle_deg, float no_load_speed_deg_s, float counts_per_deg) {
    angle_deg_[link] = angle_deg;
    no_load_deg_s_[link] = no_load_speed_deg_s;
    counts_per_deg_[link] = counts_per_deg;
    publish();
  }

  void step(float dt_s) {
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      if (!motors_.on) continue;  // the worm holds the leg
      const float duty = motors_.duties[i];
      const float magnitude = (duty < 0.0f ? -duty : duty) - kDeadZoneDuty;
      if (magnitude <= 0.0f) continue;
      const float speed = magnitude / (1.0f - kDeadZoneDuty) * no_load_deg_s_[i];
      angle_deg_[i] += (duty < 0.0f ? -speed : speed) * dt_s;
    }
    publish();
  }

  float angle_deg(uint8_t link) const { return angle_deg_[link]; }

 private:
  void publish() {
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      const float c = angle_deg_[i] * counts_per_deg_[i];
      encoders_.counts[i] = static_cast<int32_t>(c < 0.0f ? c - 0.5f : c + 0.5f);
    }
  }

  const BenchMotors& motors_;
  BenchEncoders& encoders_;
  float angle_deg_[hal::kLinkCount] = {0.0f, 0.0f};
  float no_load_deg_s_[hal::kLinkCount] = {37.5f, 300.0f};
  float counts_per_deg_[hal::kLinkCount] = {10.0f, 10.0f};
};

class DeviceScenario {
 public:
  enum class Job : uint8_t { kLocked, kRunningRehap, kRunningPaper };

  // The job's two poses (start and turn-around), inside 0..90 deg.
  // Peak speeds 2.6 x 20 deg / 10 s = 5.2 deg/s and 2.6 x 25 / 10 = 6.5
  // deg/s, inside the 10 deg/s limit the configure sets. Both controllers
  // track this on the stub plant without tripping the resistance response
  // (sensitivity 0.2: lag 3.1 deg, effort excess 0.52) or a fault; the
  // untuned "paper" gains lag too far for sensitivity 0.5 at these speeds.
  static constexpr float kFemurA = 20.0f, kFemurB = 40.0f;
  static constexpr float kTibiaA = 30.0f, kTibiaB = 55.0f;
  static constexpr uint32_t kSegmentMs = 10000;

  DeviceScenario(BenchClock& clock, BenchEncoders& encoders, BenchMotors& motors, BenchLink& link,
                 BenchWatchdog& watchdog, void* device_storage)
      : clock_(clock), link_(link), host_(link), plant_(motors, encoders) {
    // A fresh wire and machine per scenario: nothing left over from the last.
    clock_.now = 0;
    link.reset();
    motors.on = false;
    motors.duties[0] = motors.duties[1] = 0.0f;
    encoders.errors[0] = encoders.errors[1] = false;
    device_ = new (device_storage) device::Device(clock, encoders, motors, link, watchdog, 7u);
  }
  ~DeviceScenario() { device_->~Device(); }

  device::Device& device() { return *device_; }
  BenchHost& host() { return host_; }

  // Boots the device with the default options and, for a running job,
  // drives it (unmeasured) to RUNNING. Returns false if it did not get there.
  // error_period_us != 0 replaces the default error task period (to
  // measure the paper's 150 us when the default differs).
  bool setup(Job job, uint32_t error_period_us = 0) {
    job_ = job;
    device::DeviceOptions options;  // the defaults a port starts from
    if (error_period_us != 0) options.error_period_us = error_period_us;
    for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
      plant_.set(i, i == 0 ? kFemurA : kTibiaA, i == 0 ? 37.5f : 300.0f,
                 options.calibration[i].counts_per_deg);
    }
    device_->set_options(options);
    device_->start();
    if (job == Job::kLocked) return device_->state() == DeviceState::kLocked;

    protocol::Configure c;
    c.femur = {0.0f, 90.0f, 10.0f};
    c.tibia = {0.0f, 90.0f, 10.0f};
    c.controller = job == Job::kRunningPaper ? protocol::Controller::kPaper : protocol::Controller::kRehap;
    // No patient mass, as the host port's rig: the stub plant has no gravity
    // to feed forward. "rehap" evaluates its gravity model all the same
    // (same cost), with zero torque.
    c.patient_height_m = 0.0f;
    c.patient_weight_kg = 0.0f;
    c.resistance_sensitivity = 0.2f;
    protocol::seal_configure(c);
    host_.send(c);
    advance_unmeasured(5000u);
    protocol::Unlock u;
    u.config_crc = c.config_crc;
    host_.send(u);
    advance_unmeasured(5000u);
    if (device_->state() != DeviceState::kIdle) return false;
    topping_up_ = true;
    for (int k = 0; k < 4; ++k) queue_next();
    advance_unmeasured(100000u);
    return device_->state() == DeviceState::kRunning;
  }

  // Between two measured polls: moves time to the device's next release,
  // advances the plant, delivers what the host sends by then (heartbeats
  // every 100 ms, a new segment whenever one completed), decodes what the
  // device wrote. Returns the time now.
  uint32_t step() {
    const uint32_t wait = device_->tasks().us_until_next_release();
    const uint32_t dt = wait > 0u ? wait : 1u;
    clock_.now = clock_.now + dt;
    plant_.step(static_cast<float>(dt) * 1.0e-6f);
    host_side();
    return clock_.now;
  }

  // The run went as intended: still in the state the job expects, no fault,
  // nothing rejected, reports and heartbeats flowing.
  bool healthy() const {
    const DeviceState want =
        job_ == Job::kLocked ? DeviceState::kLocked : DeviceState::kRunning;
    return device_->state() == want && host_.faults == 0 && host_.rejected == 0 && host_.naks == 0 &&
           host_.bad_frames == 0 && device_->tasks().total_misses() == 0;
  }

 private:
  void host_side() {
    const uint32_t now = clock_.now;
    if (now - last_host_heartbeat_us_ >= 100000u) {
      last_host_heartbeat_us_ = now;
      protocol::HostHeartbeat hb;
      hb.host_time_ms = now / 1000u;
      host_.send(hb);
    }
    // Keep three segments ahead of the one running, as a gateway would.
    if (topping_up_ && sent_segments_ < host_.completed + 4u) {
      queue_next();
    }
    host_.drain();
  }

  void queue_next() {
    protocol::QueueSegment s;
    s.segment_id = ++sent_segments_;
    s.duration_ms = kSegmentMs;
    const bool out = (sent_segments_ % 2u) == 1u;
    s.femur_start_deg = out ? kFemurA : kFemurB;
    s.femur_end_deg = out ? kFemurB : kFemurA;
    s.tibia_start_deg = out ? kTibiaA : kTibiaB;
    s.tibia_end_deg = out ? kTibiaB : kTibiaA;
    host_.send(s);
  }

  void advance_unmeasured(uint32_t us) {
    const uint32_t end = clock_.now + us;
    while (static_cast<int32_t>(clock_.now - end) < 0) {
      device_->poll();
      step();
    }
  }

  BenchClock& clock_;
  BenchLink& link_;
  BenchHost host_;
  BenchPlant plant_;
  device::Device* device_ = nullptr;
  Job job_ = Job::kLocked;
  uint32_t sent_segments_ = 0;
  bool topping_up_ = false;
  uint32_t last_host_heartbeat_us_ = 0;
};

}  // namespace rehap::bench
