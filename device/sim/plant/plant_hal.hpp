// The plant seen through the firmware's hardware doors, so the simulator
// can hand the core a Plant as its motors and encoders:
//
//   rehap::sim::Plant plant(params);
//   rehap::sim::PlantMotorOutput motors(plant);    // hal::MotorOutput
//   rehap::sim::PlantEncoderInput encoders(plant); // hal::EncoderInput
//   ... each tick: core runs, then plant.step(tick_s) ...
//
// Duty goes straight into the plant (it is read at the next step); the
// bridge starts disabled, as the Due's enable line does at reset, and the
// first set_duty enables it, as host::FakeMotor does.
#pragma once

#include "hal/hardware.hpp"
#include "plant.hpp"

namespace rehap::sim {

class PlantMotorOutput final : public hal::MotorOutput {
 public:
  explicit PlantMotorOutput(Plant& plant) : plant_(plant) { disable(); }

  void set_duty(hal::Link link, float duty) override {
    enabled_ = true;
    plant_.set_bridge_enabled(true);
    plant_.set_duty(link, static_cast<double>(duty));
  }
  void disable() override {
    enabled_ = false;
    plant_.set_bridge_enabled(false);
    plant_.set_duty(hal::Link::kFemur, 0.0);
    plant_.set_duty(hal::Link::kTibia, 0.0);
  }
  bool enabled() const override { return enabled_; }

 private:
  Plant& plant_;
  bool enabled_ = false;
};

class PlantEncoderInput final : public hal::EncoderInput {
 public:
  explicit PlantEncoderInput(const Plant& plant) : plant_(plant) {}

  int32_t count(hal::Link link) const override { return plant_.encoder_count(link); }
  bool quadrature_error(hal::Link link) const override { return plant_.quadrature_error(link); }

 private:
  const Plant& plant_;
};

}  // namespace rehap::sim
