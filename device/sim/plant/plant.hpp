// The physical machine rehap-sim puts under the firmware: the patient's leg
// on the two links, the two wiper motors with their H-bridges, the worm
// gears, the femur's chain gearbox, the bearings and the encoders.
//
// Drive it like the hardware: each tick, hand it the duty the firmware
// wrote to hal::MotorOutput (set_duty, set_bridge_enabled), advance it by
// the tick (step), and hand the firmware its encoder counts (encoder_count,
// quadrature_error) through hal::EncoderInput. plant_hal.hpp has adapters
// that do exactly that. calibration() gives the counts -> degrees mapping
// to configure the firmware with (device::LinkCalibration).
//
// Per joint, with N the total reduction (worm 60, times 8 on the femur),
// T = N (Kt i - b_m N w) the motor's torque seen at the joint through an
// ideal gear, L the torque the gear must supply to hold the load (gravity,
// Coriolis, the patient), J N^2 the rotor's inertia reflected and M(q) the
// leg's (leg_dynamics.hpp); the mesh is rigid, so
//
//   (M + J N^2) q'' = T - L - b_j q' - F      F: Coulomb terms, below
//
// The worm gear. Its mesh friction grows with the torque g it delivers:
// |F_mesh| = k |g|. Driving the load (g along the motion), the gear
// passes T / (1 + k) = eta T, so k_drive = 1/eta - 1 (eta: worm times
// chain). When the load would drive the gear (lowering), the motor must
// still push: T = eta_back g with eta_back = (2 - 1/eta_worm) x chain
// efficiency, k_over = 1 - eta_back. With eta_worm < 0.5, eta_back < 0 and
// k_over > 1: with the motor off the mesh holds any load, so neither
// gravity nor the patient nor the other link can move a link (the worm
// does not back-drive). With worm_efficiency = 1 the gear is ideal and
// back-drivable (the energy test's free pendulum).
// F also holds the joint's Coulomb friction, the motor's own (times N) and
// a resisting patient. Stick and slip are solved exactly each substep
// (stick_slip.hpp: the friction impulse is the one that stops the joint if
// it can, else the full Coulomb value), so links stay put at rest without
// chatter. How much of the leg's inertial torque enters g, and why not all
// of it, is explained there.
//
// Electrics, per motor: the H-bridge applies V = duty' x supply, duty'
// being the duty with the dead zone taken out (|duty| < pwm_dead_zone gives
// 0 V; above it the rest of the range is stretched back to 0..1), averaged
// over the PWM period. L di/dt = V - R i - Ke N w, integrated exactly over
// a substep (stable for any inductance); motor_inductance_h = 0 makes the
// current quasi-static. Bridge disabled or wire cut: the circuit is open,
// i = 0 (freewheel diodes only conduct above the supply voltage, which the
// back-EMF of a self-locked motor never reaches).
//
// Integration: explicit midpoint for the smooth part, with the friction
// solved exactly at the velocity level (time-stepping), at substep_s
// (0.2 ms by default). Cost and accuracy: see README.md.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>

#include "hal/hardware.hpp"
#include "leg_dynamics.hpp"
#include "load_profile.hpp"
#include "plant_params.hpp"
#include "stick_slip.hpp"

namespace rehap::sim {

// The firmware's encoder scale for a link: angle_deg = zero_offset_deg +
// count / counts_per_deg (the same fields as device::LinkCalibration).
struct EncoderCalibration {
  double counts_per_deg = 0.0;
  double zero_offset_deg = 0.0;
};

class Plant {
 public:
  explicit Plant(const PlantParams& params = PlantParams{});

  // ---- inputs, as the firmware writes them -------------------------------
  // Signed duty in [-1, 1] (clamped); positive drives the angle up.
  void set_duty(hal::Link link, double duty);
  // The H-bridges' enable line (hal::MotorOutput::disable clears it).
  void set_bridge_enabled(bool enabled) { bridge_enabled_ = enabled; }

  // Advances the plant by dt_s, in equal substeps of at most substep_s.
  // Patient load profiles are sampled once per call, at its start.
  void step(double dt_s);

  // ---- outputs, as the firmware reads them -------------------------------
  int32_t encoder_count(hal::Link link) const;
  bool quadrature_error(hal::Link link) const { return joint(link).quadrature_error; }
  EncoderCalibration calibration(hal::Link link) const;

  // ---- the truth, for tests, logs and the benchmark -----------------------
  double time_s() const { return time_s_; }
  double angle_deg(hal::Link link) const;
  double speed_deg_s(hal::Link link) const;
  double current_a(hal::Link link) const { return joint(link).current_a; }
  // Joint-side motor torque through an ideal gear (T above), N m.
  double motor_torque_nm(hal::Link link) const;
  // Holding torque gravity demands of each joint at the present pose.
  std::array<double, 2> gravity_torque_nm() const;
  // Torque at the joint the motor can deliver at stall (speed 0) at the
  // present supply voltage, through the gears' driving efficiency, minus
  // the motor's and joint's Coulomb friction.
  double stall_torque_nm(hal::Link link) const;
  // Kinetic (leg + rotors) plus potential energy, J.
  double energy_j() const;
  double supply_voltage_v() const { return std::max(0.0, params_.supply_voltage_v - supply_drop_v_); }
  const LegBodies& bodies() const { return leg_; }
  const PlantParams& params() const { return params_; }
  double total_ratio(hal::Link link) const { return joint(link).ratio; }

  // ---- fault injection (the caller schedules them) ------------------------
  // The count freezes at its present value (a broken or unplugged encoder);
  // releasing it resumes counting from the true angle.
  void set_encoder_stuck(hal::Link link, bool stuck);
  // Counts lost or gained by noise: the count jumps by jump_counts for good
  // and, if flag, the decoder's quadrature-error flag is raised (sticky
  // until clear_quadrature_error, as on the Due's TC decoder).
  void inject_encoder_jump(hal::Link link, int32_t jump_counts, bool flag = true);
  void clear_quadrature_error(hal::Link link) { joint(link).quadrature_error = false; }
  // The joint is locked mechanically (a jammed gear or an obstacle): it does
  // not move whatever the motor does; the motor draws stall current.
  void set_jammed(hal::Link link, bool jammed) { joint(link).jammed = jammed; }
  // The motor's cable is cut: no current, no torque (the worm still holds).
  void set_wire_cut(hal::Link link, bool cut) { joint(link).wire_cut = cut; }
  // The supply sags by drop_v below supply_voltage_v (0 restores it).
  void set_supply_drop_v(double drop_v) { supply_drop_v_ = drop_v; }
  // A patient's torque at the joint (load_profile.hpp), in plant time;
  // an empty profile removes it.
  void set_patient_load(hal::Link link, const LoadProfile& profile) { joint(link).patient = profile; }

 private:
  struct Joint {
    // constants
    double ratio = 1.0;              // total reduction, motor : joint
    double reflected_inertia = 0.0;  // rotor J N^2, kg m^2
    double k_drive = 0.0;            // mesh friction per unit load, driving
    double k_over = 0.0;             // ... when the load would drive the gear
    double joint_coulomb_nm = 0.0;   // bearings (and chain), after the gear
    double motor_coulomb_nm = 0.0;   // brushes, reflected: before the gear
    double viscous = 0.0;            // joint viscous, N m s/rad
    double drive_efficiency = 1.0;   // worm (x chain)
    double counts_per_rad = 0.0;     // encoder, at the joint
    double zero_rad = 0.0;           // angle at count 0
    // state
    double angle_rad = 0.0;
    double speed_rad_s = 0.0;
    double current_a = 0.0;
    double duty = 0.0;
    double friction_nm = 0.0;   // Coulomb torque of the last substep
    // faults and loads
    bool stuck = false;
    int32_t stuck_count = 0;
    int32_t jump_counts = 0;
    bool quadrature_error = false;
    bool jammed = false;
    bool wire_cut = false;
    LoadProfile patient;
  };

  Joint& joint(hal::Link link) { return joints_[static_cast<size_t>(link)]; }
  const Joint& joint(hal::Link link) const { return joints_[static_cast<size_t>(link)]; }
  int32_t true_count(const Joint& j) const;
  void substep(double h, const std::array<double, 2>& fixed_load_nm, const std::array<double, 2>& resist_nm);
  void update_current(Joint& j);
  StickSlipProblem problem(double a, double b, double ad, double bd, double h,
                           const std::array<double, 2>& fixed_load_nm, const std::array<double, 2>& resist_nm) const;

  PlantParams params_;
  LegBodies leg_;
  std::array<Joint, hal::kLinkCount> joints_;
  bool bridge_enabled_ = true;
  double supply_drop_v_ = 0.0;
  double time_s_ = 0.0;
  double cached_h_ = -1.0;      // the substep the current decay was computed for
  double current_decay_ = 0.0;  // exp(-h R / L)
};

}  // namespace rehap::sim
