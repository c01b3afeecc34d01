// The generated envelope header carries exactly the routines package's
// numbers: one source of truth for the hard limits in both languages.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "envelope.hpp"

TEST(Envelope, MatchesTheRoutinesPackageJson) {
  std::ifstream file(REHAP_REPO_ROOT "/routines/src/rehap_routines/envelope.json");
  ASSERT_TRUE(file.good());
  const auto json = nlohmann::json::parse(file);
  const rehap::envelope::LinkEnvelope* links[] = {&rehap::envelope::kFemur, &rehap::envelope::kTibia};
  const char* names[] = {"femur", "tibia"};
  for (int i = 0; i < 2; ++i) {
    EXPECT_FLOAT_EQ(links[i]->min_deg, json[names[i]]["min_deg"].get<float>()) << names[i];
    EXPECT_FLOAT_EQ(links[i]->max_deg, json[names[i]]["max_deg"].get<float>()) << names[i];
    EXPECT_FLOAT_EQ(links[i]->max_speed_deg_s, json[names[i]]["max_speed_deg_s"].get<float>()) << names[i];
    EXPECT_LT(links[i]->min_deg, links[i]->max_deg) << names[i];
  }
  EXPECT_FLOAT_EQ(rehap::envelope::kDefaultSpeedDegS, json["default_speed_deg_s"].get<float>());
}
