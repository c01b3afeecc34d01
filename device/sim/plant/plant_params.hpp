// Every number of the plant model (leg + links + motors + gears + encoders),
// by name and unit, and how a plant file sets them.
//
// A plant file is a flat JSON object of name -> number, the names being the
// fields below (device/sim/plant_default.json lists all of them; README.md
// beside this file gives each one's unit, default and source). Keys that
// start with "_" are comments and are ignored; any other unknown key is an
// error that names it, so a typo never silently runs the default plant.
// A file may list only some names: the rest keep the compiled defaults,
// which a test holds equal to plant_default.json.
//
// Booleans (encoder_on_motor_shaft) are numbers 0/1 so that every parameter
// can be overridden the same way, by name -> double (the batch scenario's
// "plant" object, the command line's --patient).
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

namespace rehap::sim {

struct PlantParams {
  // Patient (paper §2.3: 1.50-1.80 m, up to 80 kg).
  double patient_height_m = 1.75;
  double patient_weight_kg = 75.0;

  // Anthropometry: link lengths as fractions of height (paper eq. 1-2),
  // clamped to the links' adjustable range; masses as fractions of body
  // weight (paper Table 2); centres of mass and radii of gyration (about the
  // centre) as fractions of the segment length (Winter). The thigh's
  // segment is the femur link (hip to knee, 0.245 H). The shank's is
  // Winter's leg, knee to ankle (0.246 H): the tibia link (0.285 H) reaches
  // the sole, past the ankle, and Winter's 0.606 is not a fraction of it.
  double femur_length_fraction = 0.245;
  double tibia_length_fraction = 0.285;
  double shank_length_fraction = 0.246;
  double link_min_length_m = 0.3;
  double link_max_length_m = 0.5;
  double thigh_mass_fraction = 0.103;
  double shank_mass_fraction = 0.058;
  double thigh_com_fraction = 0.433;
  double shank_com_fraction = 0.606;
  double thigh_gyration_fraction = 0.323;
  double shank_gyration_fraction = 0.416;

  // The robot's own moving masses (estimates: the paper gives none).
  double femur_link_mass_kg = 1.5;
  double femur_link_com_fraction = 0.5;
  double femur_link_gyration_fraction = 0.289;  // uniform bar: 1/sqrt(12)
  double tibia_link_mass_kg = 1.0;
  double tibia_link_com_fraction = 0.5;
  double tibia_link_gyration_fraction = 0.289;
  double tibia_motor_mass_kg = 1.6;  // carried at the knee by the femur link
  double gravity_m_s2 = 9.81;

  // The wiper motor (both links use the same model) and its H-bridge.
  double supply_voltage_v = 12.0;
  double motor_resistance_ohm = 0.6;
  double motor_inductance_h = 0.001;  // 0: current follows voltage at once
  double motor_back_emf_v_s_rad = 0.035;
  double motor_torque_constant_nm_a = 0.035;
  double motor_rotor_inertia_kg_m2 = 2.0e-5;
  double motor_coulomb_friction_nm = 0.02;      // at the motor shaft
  double motor_viscous_friction_nm_s_rad = 1.7e-4;  // at the motor shaft
  double pwm_dead_zone = 0.04;  // |duty| below this gives 0 V

  // Gears: the worm inside each wiper motor, the femur's chain gearbox.
  double worm_gear_ratio = 60.0;
  double worm_efficiency = 0.4;  // driving; < 0.5 means self-locking
  double femur_chain_ratio = 8.0;
  double femur_chain_efficiency = 0.9;

  // Joint bearings (and the chain, for the femur), at the joint.
  double femur_coulomb_friction_nm = 1.0;
  double femur_viscous_friction_nm_s_rad = 0.5;
  double tibia_coulomb_friction_nm = 0.3;
  double tibia_viscous_friction_nm_s_rad = 0.1;

  // Incremental quadrature encoders: counts (edges) per revolution of the
  // shaft they sit on; on the joint (0) or on the motor shaft (1).
  double femur_encoder_counts_per_rev = 4000.0;
  double tibia_encoder_counts_per_rev = 4000.0;
  double encoder_on_motor_shaft = 0.0;

  // Pose at power-up (the encoders count from here) and the integrator.
  double femur_initial_deg = 0.0;
  double tibia_initial_deg = 0.0;
  double substep_s = 0.0002;

  // The patient's height and weight, the two numbers set most often.
  void set_patient(double height_m, double weight_kg) {
    patient_height_m = height_m;
    patient_weight_kg = weight_kg;
  }
};

// A bad plant file or override: the message names the file, the parameter
// and what was wrong.
class PlantParamError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One row of the parameter table: the single list every loader, the
// validator and the documentation test walk.
struct PlantParamInfo {
  const char* name;
  const char* unit;
  double PlantParams::*field;
  double min;  // inclusive bounds a value must respect
  double max;
};
const std::vector<PlantParamInfo>& plant_param_table();

// Value of a parameter by name; throws PlantParamError for an unknown name.
double get_param(const PlantParams& params, const std::string& name);
// Sets one parameter by name; throws for an unknown name (the message lists
// the closest known names) or a value outside its bounds.
void set_param(PlantParams& params, const std::string& name, double value);
// Applies name -> value overrides in order (std::map: sorted by name).
void apply_overrides(PlantParams& params, const std::map<std::string, double>& overrides);

// Parses a plant file's text on top of `base` (the compiled defaults unless
// given). `origin` names the source in error messages.
PlantParams parse_plant_params(const std::string& json_text, const std::string& origin = "plant file",
                               const PlantParams& base = PlantParams{});
// Reads a plant file, then applies the overrides.
PlantParams load_plant_params(const std::string& path, const std::map<std::string, double>& overrides = {});

// Cross-parameter checks (min < max length, ...); throws PlantParamError.
void validate(const PlantParams& params);

}  // namespace rehap::sim
