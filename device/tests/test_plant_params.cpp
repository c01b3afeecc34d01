// The plant file: every parameter named once, loaded, overridden, checked.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "plant_params.hpp"

namespace rehap::sim {
namespace {

const std::string kDefaultFile = std::string(REHAP_REPO_ROOT) + "/device/sim/plant_default.json";
const std::string kReadme = std::string(REHAP_REPO_ROOT) + "/device/sim/plant/README.md";

std::string read(const std::string& path) {
  std::ifstream file(path);
  std::ostringstream text;
  text << file.rdbuf();
  return text.str();
}

TEST(PlantParams, DefaultFileListsEveryParameterWithTheCompiledDefault) {
  const nlohmann::json file = nlohmann::json::parse(read(kDefaultFile));
  const PlantParams defaults;
  size_t listed = 0;
  for (const auto& info : plant_param_table()) {
    ASSERT_TRUE(file.contains(info.name)) << info.name << " missing from plant_default.json";
    EXPECT_DOUBLE_EQ(file.at(info.name).get<double>(), defaults.*(info.field)) << info.name;
    ++listed;
  }
  for (const auto& [name, value] : file.items()) {
    if (name[0] != '_') {
      EXPECT_NO_THROW(get_param(defaults, name)) << name;
    }
  }
  EXPECT_EQ(listed, plant_param_table().size());
}

TEST(PlantParams, ReadmeDocumentsEveryParameter) {
  const std::string readme = read(kReadme);
  ASSERT_FALSE(readme.empty());
  for (const auto& info : plant_param_table()) {
    EXPECT_NE(readme.find(std::string("`") + info.name + "`"), std::string::npos) << info.name << " undocumented";
  }
}

TEST(PlantParams, LoadsTheDefaultFileAndAppliesOverridesByName) {
  const PlantParams params = load_plant_params(kDefaultFile, {{"supply_voltage_v", 11.0}, {"patient_weight_kg", 80.0}});
  EXPECT_DOUBLE_EQ(params.supply_voltage_v, 11.0);
  EXPECT_DOUBLE_EQ(params.patient_weight_kg, 80.0);
  EXPECT_DOUBLE_EQ(params.worm_gear_ratio, 60.0);
}

TEST(PlantParams, PartialFileKeepsTheOtherDefaultsAndSkipsComments) {
  const PlantParams params =
      parse_plant_params(R"({"_comment": "a lighter patient", "patient_weight_kg": 50, "encoder_on_motor_shaft": true})");
  EXPECT_DOUBLE_EQ(params.patient_weight_kg, 50.0);
  EXPECT_DOUBLE_EQ(params.encoder_on_motor_shaft, 1.0);
  EXPECT_DOUBLE_EQ(params.motor_resistance_ohm, PlantParams{}.motor_resistance_ohm);
}

TEST(PlantParams, UnknownOverrideIsRejectedByName) {
  PlantParams params;
  try {
    apply_overrides(params, {{"motor_resistence_ohm", 0.7}});
    FAIL() << "no error";
  } catch (const PlantParamError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("\"motor_resistence_ohm\""), std::string::npos) << message;
    EXPECT_NE(message.find("did you mean \"motor_resistance_ohm\""), std::string::npos) << message;
  }
}

TEST(PlantParams, UnknownNameInAFileIsRejectedWithTheFileName) {
  try {
    parse_plant_params(R"({"supply_voltage": 12})", "my_plant.json");
    FAIL() << "no error";
  } catch (const PlantParamError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("my_plant.json"), std::string::npos) << message;
    EXPECT_NE(message.find("\"supply_voltage\""), std::string::npos) << message;
  }
}

TEST(PlantParams, BadValuesAreRejected) {
  EXPECT_THROW(parse_plant_params(R"({"worm_efficiency": 0})"), PlantParamError);
  EXPECT_THROW(parse_plant_params(R"({"supply_voltage_v": "12"})"), PlantParamError);
  EXPECT_THROW(parse_plant_params(R"([1, 2])"), PlantParamError);
  EXPECT_THROW(parse_plant_params("{not json"), PlantParamError);
  EXPECT_THROW(parse_plant_params(R"({"link_min_length_m": 0.6})"), PlantParamError);
  EXPECT_THROW(parse_plant_params(R"({"encoder_on_motor_shaft": 0.5})"), PlantParamError);
  EXPECT_THROW(load_plant_params("/nonexistent/plant.json"), PlantParamError);
}

TEST(PlantParams, PatientIsSettableOnItsOwn) {
  PlantParams params;
  params.set_patient(1.5, 45.0);
  EXPECT_DOUBLE_EQ(get_param(params, "patient_height_m"), 1.5);
  EXPECT_DOUBLE_EQ(get_param(params, "patient_weight_kg"), 45.0);
}

}  // namespace
}  // namespace rehap::sim
