// A whole device on the desk; see host_rig.hpp.
#include "host_rig.hpp"

namespace rehap::host {

HostRig::HostRig(uint32_t boot_id)
    : device(clock, encoder, motor, wire.device(), watchdog, boot_id), host(wire.host()) {
  // The no-load speeds the controllers' feed-forward assumes: femur through
  // the 1:8 chain, tibia direct.
  plant.link(hal::Link::kFemur).no_load_speed_deg_s = 37.5f;
  plant.link(hal::Link::kTibia).no_load_speed_deg_s = 300.0f;
}

void HostRig::start(const device::DeviceOptions& options) {
  for (size_t i = 0; i < hal::kLinkCount; ++i) {
    const hal::Link link = static_cast<hal::Link>(i);
    plant.link(link).counts_per_deg = options.calibration[i].counts_per_deg;
    plant.link(link).zero_offset_deg = options.calibration[i].zero_offset_deg;
  }
  plant.publish();
  device.set_options(options);
  device.set_reset_cause(reset_cause);
  device.start();
}

void HostRig::advance_us(uint32_t us) {
  for (uint32_t t = 0; t < us; t += kStepUs) {
    clock.advance_us(kStepUs);
    plant.step(static_cast<float>(kStepUs) * 1.0e-6f);
    if (heartbeats && clock.now_us() - last_heartbeat_us_ >= 100000u) {
      last_heartbeat_us_ = clock.now_us();
      protocol::HostHeartbeat hb;
      hb.host_time_ms = clock.now_us() / 1000u;
      host.send(hb);
    }
    device.poll();
    host.poll();
  }
}

uint32_t HostRig::configure(float min_deg, float max_deg, float max_speed_deg_s,
                            float resistance_sensitivity, protocol::Controller controller) {
  protocol::Configure c;
  c.femur = {min_deg, max_deg, max_speed_deg_s};
  c.tibia = {min_deg, max_deg, max_speed_deg_s};
  c.controller = controller;
  // No patient mass: the integrator plant has no gravity to feed forward.
  c.patient_height_m = 0.0f;
  c.patient_weight_kg = 0.0f;
  c.resistance_sensitivity = resistance_sensitivity;
  protocol::seal_configure(c);
  host.send(c);
  return c.config_crc;
}

bool HostRig::configure_and_unlock(float min_deg, float max_deg, float max_speed_deg_s,
                                   float resistance_sensitivity, protocol::Controller controller) {
  const uint32_t crc = configure(min_deg, max_deg, max_speed_deg_s, resistance_sensitivity, controller);
  advance_ms(5);
  protocol::Unlock u;
  u.config_crc = crc;
  host.send(u);
  const bool idle = run_until([&] { return device.state() == DeviceState::kIdle; }, 100);
  sync_anchor();
  return idle;
}

void HostRig::sync_anchor() {
  anchor_deg_[0] = device.reference_deg(hal::Link::kFemur);
  anchor_deg_[1] = device.reference_deg(hal::Link::kTibia);
}

void HostRig::queue_move(uint32_t id, uint32_t duration_ms, float femur_end_deg,
                         float tibia_end_deg) {
  protocol::QueueSegment s;
  s.segment_id = id;
  s.duration_ms = duration_ms;
  s.femur_start_deg = anchor_deg(hal::Link::kFemur);
  s.tibia_start_deg = anchor_deg(hal::Link::kTibia);
  s.femur_end_deg = femur_end_deg;
  s.tibia_end_deg = tibia_end_deg;
  host.send(s);
  anchor_deg_[0] = femur_end_deg;
  anchor_deg_[1] = tibia_end_deg;
}

}  // namespace rehap::host
