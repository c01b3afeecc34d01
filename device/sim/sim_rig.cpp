// rehap-sim's machine; see sim_rig.hpp.
#include "sim_rig.hpp"

#include <algorithm>
#include <cstdio>
#include <cstdlib>

namespace rehap::sim {

// ---------------------------------------------------------------------------
// NoisyLink

size_t NoisyLink::mangle(uint8_t* data, size_t length, const Rates& r, std::mt19937_64& rng) {
  if (r.corrupt <= 0.0 && r.drop <= 0.0) return length;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::uniform_int_distribution<int> byte(1, 255);
  size_t kept = 0;
  for (size_t i = 0; i < length; ++i) {
    if (r.drop > 0.0 && u(rng) < r.drop) {
      ++dropped_;
      continue;
    }
    uint8_t b = data[i];
    if (r.corrupt > 0.0 && u(rng) < r.corrupt) {
      b = static_cast<uint8_t>(b ^ static_cast<uint8_t>(byte(rng)));  // never the same byte
      ++corrupted_;
    }
    data[kept++] = b;
  }
  return kept;
}

size_t NoisyLink::read(uint8_t* out, size_t capacity) {
  // Bytes are lost on the way in: read, mangle, hand over what is left (a
  // read of zero while bytes were dropped is the same as a quiet line).
  const size_t n = inner_.read(out, capacity);
  const size_t kept = mangle(out, n, rx_, rx_rng_);
  if (debug_) {
    for (size_t i = 0; i < kept; ++i) {
      for (auto r = debug_decoder_.push(out[i]); r != protocol::FrameDecoder::Result::kNeedMore; r = debug_decoder_.poll()) {
        if (r == protocol::FrameDecoder::Result::kFrame) {
          const protocol::FrameView f = debug_decoder_.frame();
          std::fprintf(stderr, "  device rx seq=%u type=0x%02x len=%zu\n", f.seq, f.payload[0], f.payload_length);
        } else {
          std::fprintf(stderr, "  device rx bad frame\n");
        }
      }
    }
  }
  return kept;
}

size_t NoisyLink::write(const uint8_t* data, size_t length) {
  if (tx_.corrupt <= 0.0 && tx_.drop <= 0.0) return inner_.write(data, length);
  uint8_t buffer[512];
  size_t done = 0;
  while (done < length) {
    const size_t chunk = std::min(sizeof buffer, length - done);
    std::copy(data + done, data + done + chunk, buffer);
    const size_t kept = mangle(buffer, chunk, tx_, tx_rng_);
    const size_t written = inner_.write(buffer, kept);
    if (written < kept) return done + written;  // a full line: the rest is the device's to count
    done += chunk;
  }
  return length;
}

// ---------------------------------------------------------------------------
// SimRig

SimRig::SimRig(const PlantParams& params, uint32_t boot_id, uint64_t seed)
    : plant_(params), noisy_(wire_.device(), seed) {
  device_ = std::make_unique<device::Device>(clock_, encoders_, motors_, noisy_, watchdog_, boot_id);
}

device::DeviceOptions SimRig::options() const {
  device::DeviceOptions o;
  for (size_t i = 0; i < hal::kLinkCount; ++i) {
    const EncoderCalibration cal = plant_.calibration(static_cast<hal::Link>(i));
    o.calibration[i].counts_per_deg = static_cast<float>(cal.counts_per_deg);
    o.calibration[i].zero_offset_deg = static_cast<float>(cal.zero_offset_deg + 0.5 / cal.counts_per_deg);
  }
  return o;
}

void SimRig::start() { start(options()); }

void SimRig::start(const device::DeviceOptions& options) {
  device_->set_options(options);
  device_->start();
}

void SimRig::sync_plant() {
  if (now_us_ > plant_us_) {
    plant_.step(static_cast<double>(now_us_ - plant_us_) * 1e-6);
    plant_us_ = now_us_;
  }
}

void SimRig::run_until_us(uint64_t t_us) {
  while (now_us_ < t_us) {
    uint64_t wait = device_->tasks().us_until_next_release();
    if (wait == 0) wait = 1;  // poll() just ran everything due; never spin in place
    now_us_ = std::min(t_us, now_us_ + wait);
    clock_.set_us(static_cast<uint32_t>(now_us_));
    device_->poll();
    ++polls_;
  }
}

void SimRig::shut_down() {
  device_->emergency_stop();
  motors_.disable();
  sync_plant();
}

void SimRig::apply_duty(hal::Link link) {
  sync_plant();
  const size_t i = index(link);
  plant_.set_bridge_enabled(enabled_);
  if (!enabled_) {
    plant_.set_duty(link, 0.0);
    return;
  }
  double duty = static_cast<double>(commanded_[i]);
  if (stuck_[i]) duty = stuck_duty_[i];
  if (reversed_[i]) duty = -duty;
  plant_.set_duty(link, duty);
}

void SimRig::Motors::set_duty(hal::Link link, float duty) {
  rig_.enabled_ = true;
  rig_.commanded_[index(link)] = duty;
  rig_.apply_duty(link);
}

void SimRig::Motors::disable() {
  rig_.enabled_ = false;
  rig_.commanded_[0] = rig_.commanded_[1] = 0.0f;
  rig_.apply_duty(hal::Link::kFemur);
  rig_.apply_duty(hal::Link::kTibia);
}

int32_t SimRig::Encoders::count(hal::Link link) const {
  rig_.sync_plant();
  return rig_.plant_.encoder_count(link);
}

bool SimRig::Encoders::quadrature_error(hal::Link link) const {
  rig_.sync_plant();
  return rig_.plant_.quadrature_error(link);
}

}  // namespace rehap::sim
