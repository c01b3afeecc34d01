// The plant's integrator; the model is described in plant.hpp.
#include "plant.hpp"

#include <algorithm>
#include <cmath>

namespace rehap::sim {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegPerRad = 180.0 / kPi;

// The H-bridge's dead zone: nothing below it, the rest stretched to 0..1 so
// full duty is still full voltage (a minimum pulse width behaves so).
double effective_duty(double duty, double dead_zone) {
  const double magnitude = std::fabs(duty);
  if (magnitude <= dead_zone) return 0.0;
  const double stretched = (magnitude - dead_zone) / (1.0 - dead_zone);
  return duty < 0.0 ? -stretched : stretched;
}

}  // namespace

Plant::Plant(const PlantParams& params) : params_(params), leg_(leg_bodies(params)) {
  validate(params_);
  const double worm_back = 2.0 - 1.0 / params_.worm_efficiency;
  for (size_t index = 0; index < hal::kLinkCount; ++index) {
    const bool femur = index == static_cast<size_t>(hal::Link::kFemur);
    Joint& j = joints_[index];
    const double chain_ratio = femur ? params_.femur_chain_ratio : 1.0;
    const double chain_efficiency = femur ? params_.femur_chain_efficiency : 1.0;
    j.ratio = params_.worm_gear_ratio * chain_ratio;
    j.reflected_inertia = params_.motor_rotor_inertia_kg_m2 * j.ratio * j.ratio;
    j.drive_efficiency = params_.worm_efficiency * chain_efficiency;
    j.k_drive = 1.0 / j.drive_efficiency - 1.0;
    // Lowering: the load's power passes the chain first, then the worm.
    j.k_over = 1.0 - worm_back * chain_efficiency;
    j.joint_coulomb_nm = femur ? params_.femur_coulomb_friction_nm : params_.tibia_coulomb_friction_nm;
    j.motor_coulomb_nm = params_.motor_coulomb_friction_nm * j.ratio;
    j.viscous = femur ? params_.femur_viscous_friction_nm_s_rad : params_.tibia_viscous_friction_nm_s_rad;
    const double counts_per_rev = (femur ? params_.femur_encoder_counts_per_rev : params_.tibia_encoder_counts_per_rev) *
                                  (params_.encoder_on_motor_shaft != 0.0 ? j.ratio : 1.0);
    j.counts_per_rad = counts_per_rev / (2.0 * kPi);
    j.zero_rad = (femur ? params_.femur_initial_deg : params_.tibia_initial_deg) / kDegPerRad;
    j.angle_rad = j.zero_rad;
  }
}

void Plant::set_duty(hal::Link link, double duty) {
  joint(link).duty = std::isfinite(duty) ? std::clamp(duty, -1.0, 1.0) : 0.0;
}

void Plant::step(double dt_s) {
  if (!(dt_s > 0.0)) return;
  const double substeps = std::ceil(dt_s / params_.substep_s - 1e-9);
  const int n = std::max(1, static_cast<int>(substeps));
  const double h = dt_s / n;
  if (h != cached_h_ && params_.motor_inductance_h > 0.0) {
    cached_h_ = h;
    current_decay_ = std::exp(-h * params_.motor_resistance_ohm / params_.motor_inductance_h);
  }
  std::array<double, 2> fixed{};
  std::array<double, 2> resist{};
  for (size_t i = 0; i < hal::kLinkCount; ++i) {
    const LoadProfile& profile = joints_[i].patient;
    const double value = profile.at(time_s_);
    if (profile.kind == LoadProfile::Kind::kFixed) {
      fixed[i] = value;
    } else {
      resist[i] = std::fabs(value);
    }
  }
  for (int k = 0; k < n; ++k) substep(h, fixed, resist);
  time_s_ += dt_s;
}

void Plant::update_current(Joint& j) {
  if (!bridge_enabled_ || j.wire_cut) {
    j.current_a = 0.0;
    return;
  }
  const double volts = effective_duty(j.duty, params_.pwm_dead_zone) * supply_voltage_v();
  const double back_emf = params_.motor_back_emf_v_s_rad * j.ratio * j.speed_rad_s;
  const double steady = (volts - back_emf) / params_.motor_resistance_ohm;
  j.current_a = params_.motor_inductance_h > 0.0 ? steady + (j.current_a - steady) * current_decay_ : steady;
}

// The model evaluated at one state, as the friction solve wants it.
StickSlipProblem Plant::problem(double a, double b, double ad, double bd, double h,
                                const std::array<double, 2>& fixed_load_nm, const std::array<double, 2>& resist_nm) const {
  const LegTerms terms = leg_terms(leg_, a, b, ad, bd);
  const double speed[2] = {ad, bd};
  StickSlipProblem pr;
  pr.m11 = terms.m11;
  pr.m12 = terms.m12;
  pr.m22 = terms.m22;
  for (size_t i = 0; i < 2; ++i) {
    const Joint& j = joints_[i];
    StickSlipJoint& out = pr.joint[i];
    const double drive = j.ratio * (params_.motor_torque_constant_nm_a * j.current_a -
                                    params_.motor_viscous_friction_nm_s_rad * j.ratio * speed[i]);
    // What the gear must hold: gravity and Coriolis, less the patient's push.
    const double load = terms.bias[i] - fixed_load_nm[i];
    out.speed = speed[i];
    out.rhs = h * (drive - load - j.viscous * speed[i]);
    out.rotor_inertia = j.reflected_inertia;
    out.k_drive = j.k_drive;
    out.k_over = j.k_over;
    out.jammed = j.jammed;
    // The gear carries the load plus the friction after it (the joint's
    // and a resisting patient's); its mesh friction grows with that, at the
    // driving rate if the gear pushes along the motion, at the overhauling
    // rate if the load pushes the gear. The motor's own friction sits
    // before the gear and does not load the mesh.
    const double after_gear = j.joint_coulomb_nm + resist_nm[i];
    const double fixed_part = after_gear + j.motor_coulomb_nm;
    out.fixed_cap = h * fixed_part;
    out.gear_load_up = h * (load + after_gear);
    out.gear_load_down = h * (load - after_gear);
  }
  return pr;
}

// One substep, second order where the motion is smooth (explicit
// midpoint): a predictor half step, with last substep's friction torque
// standing in for this one's, gives the midpoint state; the model is
// evaluated there; the velocity update with the exact stick/slip friction
// law follows; positions advance with the mean velocity. The motor current
// is advanced first, from the speed at the start.
void Plant::substep(double h, const std::array<double, 2>& fixed_load_nm, const std::array<double, 2>& resist_nm) {
  Joint& femur = joints_[0];
  Joint& tibia = joints_[1];
  for (Joint& j : joints_) update_current(j);
  const double a0 = femur.angle_rad;
  const double b0 = tibia.angle_rad;
  const double ad0 = femur.speed_rad_s;
  const double bd0 = tibia.speed_rad_s;

  // Predictor: accelerations at the start, friction as last substep's.
  const StickSlipProblem start = problem(a0, b0, ad0, bd0, h, fixed_load_nm, resist_nm);
  const double m11 = start.m11 + femur.reflected_inertia;
  const double m22 = start.m22 + tibia.reflected_inertia;
  const double det = m11 * m22 - start.m12 * start.m12;
  const double n0 = start.joint[0].rhs / h + femur.friction_nm;
  const double n1 = start.joint[1].rhs / h + tibia.friction_nm;
  const double add = femur.jammed ? 0.0 : (m22 * n0 - start.m12 * n1) / det;
  const double bdd = tibia.jammed ? 0.0 : (m11 * n1 - start.m12 * n0) / det;
  const double half = 0.5 * h;
  const StickSlipProblem mid =
      problem(a0 + half * ad0, b0 + half * bd0, ad0 + half * add, bd0 + half * bdd, h, fixed_load_nm, resist_nm);

  // The step proper starts from the speeds at the start of the substep.
  StickSlipProblem step = mid;
  step.joint[0].speed = ad0;
  step.joint[1].speed = bd0;
  const StickSlipSolution solution = solve_stick_slip(step);

  for (size_t i = 0; i < 2; ++i) {
    Joint& j = joints_[i];
    const double start_speed = i == 0 ? ad0 : bd0;
    j.friction_nm = solution.impulse[i] / h;
    j.angle_rad += half * (start_speed + solution.speed[i]);
    j.speed_rad_s = solution.speed[i];
  }
}

int32_t Plant::true_count(const Joint& j) const {
  return static_cast<int32_t>(std::floor((j.angle_rad - j.zero_rad) * j.counts_per_rad)) + j.jump_counts;
}

int32_t Plant::encoder_count(hal::Link link) const {
  const Joint& j = joint(link);
  return j.stuck ? j.stuck_count : true_count(j);
}

EncoderCalibration Plant::calibration(hal::Link link) const {
  const Joint& j = joint(link);
  return EncoderCalibration{j.counts_per_rad / kDegPerRad, j.zero_rad * kDegPerRad};
}

double Plant::angle_deg(hal::Link link) const { return joint(link).angle_rad * kDegPerRad; }
double Plant::speed_deg_s(hal::Link link) const { return joint(link).speed_rad_s * kDegPerRad; }

double Plant::motor_torque_nm(hal::Link link) const {
  const Joint& j = joint(link);
  return j.ratio * (params_.motor_torque_constant_nm_a * j.current_a -
                    params_.motor_viscous_friction_nm_s_rad * j.ratio * j.speed_rad_s);
}

std::array<double, 2> Plant::gravity_torque_nm() const {
  return leg_terms(leg_, joints_[0].angle_rad, joints_[1].angle_rad, 0.0, 0.0).gravity;
}

double Plant::stall_torque_nm(hal::Link link) const {
  const Joint& j = joint(link);
  const double motor_nm = params_.motor_torque_constant_nm_a * supply_voltage_v() / params_.motor_resistance_ohm;
  return (motor_nm - params_.motor_coulomb_friction_nm) * j.ratio * j.drive_efficiency - j.joint_coulomb_nm;
}

double Plant::energy_j() const {
  const Joint& f = joints_[0];
  const Joint& t = joints_[1];
  const double rotors = 0.5 * (f.reflected_inertia * f.speed_rad_s * f.speed_rad_s +
                               t.reflected_inertia * t.speed_rad_s * t.speed_rad_s);
  return kinetic_energy_j(leg_, f.angle_rad, t.angle_rad, f.speed_rad_s, t.speed_rad_s) + rotors +
         potential_energy_j(leg_, f.angle_rad, t.angle_rad);
}

void Plant::set_encoder_stuck(hal::Link link, bool stuck) {
  Joint& j = joint(link);
  if (stuck && !j.stuck) j.stuck_count = true_count(j);
  j.stuck = stuck;
}

void Plant::inject_encoder_jump(hal::Link link, int32_t jump_counts, bool flag) {
  Joint& j = joint(link);
  j.jump_counts += jump_counts;
  if (flag) j.quadrature_error = true;
}

}  // namespace rehap::sim
