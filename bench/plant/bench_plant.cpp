// The plant's characteristics and cost, measured: what device/sim/plant/
// README.md quotes. Prints the wiper motor's no-load speed and stall torque
// as modelled, the three benchmark patients' gravity loads against what the
// motors can hold and lift, and the cost of a plant substep.
//
//   bench_plant [plant.json]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>

#include "plant.hpp"
#include "plant_testing.hpp"

using rehap::hal::Link;
using namespace rehap::sim;

namespace {

// Steady speed at full duty from a pose, deg/s, in the raising direction.
double speed_at(PlantParams params, Link link, double duty, double seconds = 0.3) {
  Plant plant(params);
  plant.set_duty(link, duty);
  test::run(plant, seconds);
  return plant.speed_deg_s(link);
}

// Largest load a link moves against at full duty (bisection), N m.
double stall_nm(const PlantParams& base, Link link) {
  double lo = 0.0, hi = 400.0;
  for (int i = 0; i < 40; ++i) {
    const double load = 0.5 * (lo + hi);
    PlantParams params = base;
    params.gravity_m_s2 = 0.0;
    Plant plant(params);
    plant.set_patient_load(link, LoadProfile::constant(LoadProfile::Kind::kFixed, -load));
    plant.set_duty(link, 1.0);
    test::run(plant, 0.5);
    (plant.angle_deg(link) > 0.01 ? lo : hi) = load;
  }
  return 0.5 * (lo + hi);
}

}  // namespace

int main(int argc, char** argv) {
  const PlantParams base = argc > 1 ? load_plant_params(argv[1]) : PlantParams{};
  constexpr double kRpm = 60.0 / 360.0;

  PlantParams unloaded = base;
  unloaded.gravity_m_s2 = 0.0;
  const double tibia_rpm = speed_at(unloaded, Link::kTibia, 1.0, 2.0) * kRpm;
  const double femur_deg_s = speed_at(unloaded, Link::kFemur, 1.0, 2.0);
  PlantParams ideal = unloaded;
  ideal.motor_coulomb_friction_nm = ideal.motor_viscous_friction_nm_s_rad = 0.0;
  ideal.tibia_coulomb_friction_nm = ideal.tibia_viscous_friction_nm_s_rad = 0.0;
  std::printf("no-load at %.1f V: tibia %.1f rpm (%.0f deg/s); femur %.1f deg/s = worm output %.1f rpm; "
              "frictionless %.1f rpm\n",
              base.supply_voltage_v, tibia_rpm, tibia_rpm / kRpm, femur_deg_s, femur_deg_s * kRpm * base.femur_chain_ratio,
              speed_at(ideal, Link::kTibia, 1.0, 2.0) * kRpm);
  const Plant plant(base);
  std::printf("stall at the joint: tibia %.2f N m (model %.2f), femur %.1f N m (model %.1f); "
              "motor alone through the worm %.2f N m\n",
              stall_nm(base, Link::kTibia), plant.stall_torque_nm(Link::kTibia), stall_nm(base, Link::kFemur),
              plant.stall_torque_nm(Link::kFemur),
              (base.motor_torque_constant_nm_a * base.supply_voltage_v / base.motor_resistance_ohm -
               base.motor_coulomb_friction_nm) * base.worm_gear_ratio * base.worm_efficiency);

  std::printf("\npatient        L_femur L_tibia | hip load N m (leg only, +links)  | knee load N m (leg only, +links) | "
              "raise at full duty against it: femur, tibia deg/s\n");
  for (const auto& [h, m] : {std::pair{1.50, 45.0}, {1.65, 60.0}, {1.75, 75.0}, {1.80, 80.0}}) {
    PlantParams params = base;
    params.set_patient(h, m);
    PlantParams leg_only = params;
    leg_only.femur_link_mass_kg = leg_only.tibia_link_mass_kg = leg_only.tibia_motor_mass_kg = 0.0;
    const LegBodies full = leg_bodies(params);
    const LegBodies bare = leg_bodies(leg_only);
    // Worst poses: leg straight and level for the hip, shank level for the knee.
    const double hip_bare = gravity_torque_nm(bare, 0.0, 0.0)[0];
    const double hip_full = gravity_torque_nm(full, 0.0, 0.0)[0];
    const double knee_bare = -gravity_torque_nm(bare, 90.0, 90.0)[1];
    const double knee_full = -gravity_torque_nm(full, 90.0, 90.0)[1];
    // Raising speed against the worst gravity load, held constant (gravity
    // off, the same torque as a fixed load), at full duty, 12 V.
    auto raise = [&](Link link, double load_nm) {
      PlantParams flat = params;
      flat.gravity_m_s2 = 0.0;
      Plant p(flat);
      p.set_patient_load(link, LoadProfile::constant(LoadProfile::Kind::kFixed, -load_nm));
      p.set_duty(link, 1.0);
      test::run(p, 1.0);
      return p.speed_deg_s(link);
    };
    std::printf("%.2f m %3.0f kg  %.3f   %.3f  | %6.1f  %6.1f                    | %5.1f  %5.1f                     | "
                "%6.1f  %6.1f\n",
                h, m, full.femur_length_m, full.tibia_length_m, hip_bare, hip_full, knee_bare, knee_full,
                raise(Link::kFemur, hip_full), raise(Link::kTibia, knee_full));
  }

  // Cost: both links driven, gravity on, the default substep.
  Plant timed(base);
  const int steps = 2'000'000;
  const double dt = base.substep_s;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < steps; ++i) {
    const double s = std::sin(i * 1e-4);
    timed.set_duty(Link::kFemur, 0.9 * s);
    timed.set_duty(Link::kTibia, -0.9 * s);
    timed.step(dt);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("\ncost: %.0f ns per %.1f ms substep (%.0fx real time for the plant alone); final angles %.1f %.1f\n",
              seconds / steps * 1e9, dt * 1e3, steps * dt / seconds, timed.angle_deg(Link::kFemur),
              timed.angle_deg(Link::kTibia));
  return 0;
}
