// Small helpers for driving the plant in tests and benchmarks (header-only;
// nothing in the simulator needs them).
#pragma once

#include "plant.hpp"

namespace rehap::sim::test {

// Runs the plant for duration_s in 1 ms ticks (the firmware's order of tick).
inline void run(Plant& plant, double duration_s, double tick_s = 0.001) {
  const int ticks = static_cast<int>(duration_s / tick_s + 0.5);
  for (int i = 0; i < ticks; ++i) plant.step(tick_s);
}

// A plant at a pose, the patient given.
inline PlantParams at_pose(double femur_deg, double tibia_deg, double height_m = 1.75, double weight_kg = 75.0) {
  PlantParams params;
  params.set_patient(height_m, weight_kg);
  params.femur_initial_deg = femur_deg;
  params.tibia_initial_deg = tibia_deg;
  return params;
}

// The unloaded machine: no gravity (a motor on the bench).
inline PlantParams unloaded() {
  PlantParams params;
  params.gravity_m_s2 = 0.0;
  return params;
}

}  // namespace rehap::sim::test
