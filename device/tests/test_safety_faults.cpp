// The fault list has one source of truth, faults.json; the C++ header must
// say exactly the same, and FAULTS.md must document every fault.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>

#include "safety/faults.hpp"

namespace rehap::safety {
namespace {

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

nlohmann::json faults_json() {
  return nlohmann::json::parse(read_text(std::string(REHAP_REPO_ROOT) + "/device/core/safety/faults.json"));
}

TEST(FaultList, HeaderAndJsonNameTheSameCodes) {
  const nlohmann::json doc = faults_json();
  std::set<int> codes;
  for (const auto& f : doc.at("faults")) {
    const int code = f.at("code").get<int>();
    EXPECT_TRUE(codes.insert(code).second) << "duplicate code " << code;
    EXPECT_STREQ(fault_name(static_cast<FaultCode>(code)), f.at("name").get<std::string>().c_str())
        << "code " << code;
    EXPECT_FALSE(f.at("threshold").get<std::string>().empty());
  }
  EXPECT_EQ(codes.size(), static_cast<size_t>(kFaultCodeCount));
  EXPECT_STREQ(fault_name(static_cast<FaultCode>(kFaultCodeCount)), "unknown");
}

TEST(FaultList, FaultsMdDocumentsEveryFault) {
  const std::string md = read_text(std::string(REHAP_REPO_ROOT) + "/device/FAULTS.md");
  const nlohmann::json doc = faults_json();
  for (const auto& f : doc.at("faults")) {
    const std::string name = f.at("name").get<std::string>();
    EXPECT_NE(md.find("`" + name + "`"), std::string::npos) << name << " missing from FAULTS.md";
  }
}

}  // namespace
}  // namespace rehap::safety
