// The host port; see host_port.hpp.
#include "host_port.hpp"

#include <cmath>

namespace rehap::host {

void FakeMotor::set_duty(hal::Link link, float duty) {
  ++set_duty_calls_;
  duty_[static_cast<size_t>(link)] = duty;
  enabled_ = true;
}

void FakeMotor::disable() {
  ++disable_calls_;
  if (enabled_ || disable_calls_ == 1) disabled_at_us_ = clock_ != nullptr ? clock_->now_us() : 0;
  enabled_ = false;
  duty_[0] = 0.0f;
  duty_[1] = 0.0f;
}

void FakeWatchdog::kick() {
  ++kicks_;
  last_kick_us_ = clock_ != nullptr ? clock_->now_us() : 0;
}

size_t MemoryLinkPair::End::read(uint8_t* out, size_t capacity) {
  size_t n = 0;
  while (n < capacity && !rx_->empty()) {
    out[n++] = rx_->front();
    rx_->pop_front();
  }
  return n;
}

size_t MemoryLinkPair::End::write(const uint8_t* data, size_t length) {
  size_t n = 0;
  while (n < length && tx_->size() < capacity_) tx_->push_back(data[n++]);
  return n;
}

MemoryLinkPair::MemoryLinkPair(size_t capacity) {
  device_.rx_ = &to_device_;
  device_.tx_ = &to_host_;
  device_.capacity_ = capacity;
  host_.rx_ = &to_host_;
  host_.tx_ = &to_device_;
  host_.capacity_ = capacity;
}

void IntegratorPlant::step(float dt_s) {
  for (size_t i = 0; i < hal::kLinkCount; ++i) {
    Link& l = links_[i];
    float speed = 0.0f;
    if (motor_.enabled()) {
      const float duty = motor_.duty(static_cast<hal::Link>(i));
      const float beyond = std::fabs(duty) - l.dead_zone_duty;
      if (beyond > 0.0f) {
        speed = std::copysign(beyond / (1.0f - l.dead_zone_duty), duty) * l.no_load_speed_deg_s;
      }
      // A worm gear moves only when driven: the patient can slow it, never
      // push it backwards or faster.
      const float pushed = speed + l.disturbance_deg_s;
      if (speed * pushed <= 0.0f) {
        speed = 0.0f;
      } else if (std::fabs(pushed) < std::fabs(speed)) {
        speed = pushed;
      }
    }
    l.angle_deg += speed * dt_s;
  }
  publish();
}

void IntegratorPlant::publish() {
  for (size_t i = 0; i < hal::kLinkCount; ++i) {
    const Link& l = links_[i];
    const float counts = std::round((l.angle_deg - l.zero_offset_deg) * l.counts_per_deg);
    encoder_.feed_count(static_cast<hal::Link>(i), static_cast<int32_t>(counts));
  }
}

}  // namespace rehap::host
