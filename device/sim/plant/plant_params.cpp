// The plant's parameter table, file loading and overrides; see plant_params.hpp.
#include "plant_params.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include <nlohmann/json.hpp>

namespace rehap::sim {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

#define REHAP_PARAM(name, unit, lo, hi) {#name, unit, &PlantParams::name, lo, hi}

const std::vector<PlantParamInfo> kTable = {
    REHAP_PARAM(patient_height_m, "m", 0.5, 2.5),
    REHAP_PARAM(patient_weight_kg, "kg", 0.0, 300.0),
    REHAP_PARAM(femur_length_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(tibia_length_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(shank_length_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(link_min_length_m, "m", 0.01, 2.0),
    REHAP_PARAM(link_max_length_m, "m", 0.01, 2.0),
    REHAP_PARAM(thigh_mass_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(shank_mass_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(thigh_com_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(shank_com_fraction, "1", 0.0, 1.5),
    REHAP_PARAM(thigh_gyration_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(shank_gyration_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(femur_link_mass_kg, "kg", 0.0, 50.0),
    REHAP_PARAM(femur_link_com_fraction, "1", 0.0, 1.5),
    REHAP_PARAM(femur_link_gyration_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(tibia_link_mass_kg, "kg", 0.0, 50.0),
    REHAP_PARAM(tibia_link_com_fraction, "1", 0.0, 1.5),
    REHAP_PARAM(tibia_link_gyration_fraction, "1", 0.0, 1.0),
    REHAP_PARAM(tibia_motor_mass_kg, "kg", 0.0, 50.0),
    REHAP_PARAM(gravity_m_s2, "m/s^2", 0.0, 30.0),
    REHAP_PARAM(supply_voltage_v, "V", 0.0, 60.0),
    REHAP_PARAM(motor_resistance_ohm, "ohm", 1e-4, 100.0),
    REHAP_PARAM(motor_inductance_h, "H", 0.0, 1.0),
    REHAP_PARAM(motor_back_emf_v_s_rad, "V s/rad", 0.0, 10.0),
    REHAP_PARAM(motor_torque_constant_nm_a, "N m/A", 0.0, 10.0),
    REHAP_PARAM(motor_rotor_inertia_kg_m2, "kg m^2", 0.0, 1.0),
    REHAP_PARAM(motor_coulomb_friction_nm, "N m", 0.0, 10.0),
    REHAP_PARAM(motor_viscous_friction_nm_s_rad, "N m s/rad", 0.0, 10.0),
    REHAP_PARAM(pwm_dead_zone, "1", 0.0, 0.99),
    REHAP_PARAM(worm_gear_ratio, "1", 1.0, 10000.0),
    REHAP_PARAM(worm_efficiency, "1", 0.01, 1.0),
    REHAP_PARAM(femur_chain_ratio, "1", 0.01, 1000.0),
    REHAP_PARAM(femur_chain_efficiency, "1", 0.01, 1.0),
    REHAP_PARAM(femur_coulomb_friction_nm, "N m", 0.0, 1000.0),
    REHAP_PARAM(femur_viscous_friction_nm_s_rad, "N m s/rad", 0.0, 1000.0),
    REHAP_PARAM(tibia_coulomb_friction_nm, "N m", 0.0, 1000.0),
    REHAP_PARAM(tibia_viscous_friction_nm_s_rad, "N m s/rad", 0.0, 1000.0),
    REHAP_PARAM(femur_encoder_counts_per_rev, "counts/rev", 1.0, 1e9),
    REHAP_PARAM(tibia_encoder_counts_per_rev, "counts/rev", 1.0, 1e9),
    REHAP_PARAM(encoder_on_motor_shaft, "0/1", 0.0, 1.0),
    REHAP_PARAM(femur_initial_deg, "deg", -360.0, 360.0),
    REHAP_PARAM(tibia_initial_deg, "deg", -360.0, 360.0),
    REHAP_PARAM(substep_s, "s", 1e-6, 0.01),
};

#undef REHAP_PARAM

const PlantParamInfo* find(const std::string& name) {
  for (const auto& info : kTable) {
    if (name == info.name) return &info;
  }
  return nullptr;
}

// Edit distance, to suggest the name a typo meant.
size_t distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

[[noreturn]] void unknown(const std::string& name, const std::string& origin) {
  std::string best;
  size_t best_distance = std::numeric_limits<size_t>::max();
  for (const auto& info : kTable) {
    const size_t d = distance(name, info.name);
    if (d < best_distance) {
      best_distance = d;
      best = info.name;
    }
  }
  std::ostringstream message;
  message << origin << ": unknown plant parameter \"" << name << "\"";
  if (best_distance <= 4) message << " (did you mean \"" << best << "\"?)";
  message << "; the parameters are listed in device/sim/plant/README.md";
  throw PlantParamError(message.str());
}

void set_checked(PlantParams& params, const std::string& name, double value, const std::string& origin) {
  const PlantParamInfo* info = find(name);
  if (info == nullptr) unknown(name, origin);
  if (!std::isfinite(value) || value < info->min || value > info->max) {
    std::ostringstream message;
    message << origin << ": plant parameter \"" << name << "\" = " << value << " " << info->unit
            << " is outside [" << info->min << ", " << info->max << "]";
    throw PlantParamError(message.str());
  }
  params.*(info->field) = value;
}

}  // namespace

const std::vector<PlantParamInfo>& plant_param_table() { return kTable; }

double get_param(const PlantParams& params, const std::string& name) {
  const PlantParamInfo* info = find(name);
  if (info == nullptr) unknown(name, "get_param");
  return params.*(info->field);
}

void set_param(PlantParams& params, const std::string& name, double value) {
  set_checked(params, name, value, "plant override");
  validate(params);
}

void apply_overrides(PlantParams& params, const std::map<std::string, double>& overrides) {
  for (const auto& [name, value] : overrides) set_checked(params, name, value, "plant override");
  validate(params);
}

PlantParams parse_plant_params(const std::string& json_text, const std::string& origin, const PlantParams& base) {
  nlohmann::json document;
  try {
    document = nlohmann::json::parse(json_text);
  } catch (const nlohmann::json::parse_error& error) {
    throw PlantParamError(origin + ": not valid JSON: " + error.what());
  }
  if (!document.is_object()) throw PlantParamError(origin + ": a plant file is a JSON object of name -> number");
  PlantParams params = base;
  for (const auto& [name, value] : document.items()) {
    if (!name.empty() && name[0] == '_') continue;  // comment
    double number = 0.0;
    if (value.is_boolean()) {
      number = value.get<bool>() ? 1.0 : 0.0;
    } else if (value.is_number()) {
      number = value.get<double>();
    } else {
      if (find(name) == nullptr) unknown(name, origin);
      throw PlantParamError(origin + ": plant parameter \"" + name + "\" must be a number, got " + value.dump());
    }
    set_checked(params, name, number, origin);
  }
  validate(params);
  return params;
}

PlantParams load_plant_params(const std::string& path, const std::map<std::string, double>& overrides) {
  std::ifstream file(path);
  if (!file) throw PlantParamError(path + ": cannot open plant file");
  std::ostringstream text;
  text << file.rdbuf();
  PlantParams params = parse_plant_params(text.str(), path);
  apply_overrides(params, overrides);
  return params;
}

void validate(const PlantParams& params) {
  if (!(params.link_min_length_m <= params.link_max_length_m)) {
    throw PlantParamError("plant parameters: link_min_length_m must not exceed link_max_length_m");
  }
  if (params.encoder_on_motor_shaft != 0.0 && params.encoder_on_motor_shaft != 1.0) {
    throw PlantParamError("plant parameters: encoder_on_motor_shaft must be 0 (on the joint) or 1 (on the motor)");
  }
}

}  // namespace rehap::sim
