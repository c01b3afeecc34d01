// The paper's fuzzy inference: memberships, Table 5, gain scheduling.
#include <gtest/gtest.h>

#include <cmath>

#include "control/fuzzy.hpp"
#include "control/units.hpp"

namespace {

using namespace rehap::control::fuzzy;
using rehap::control::kPi;

const Universe kFemurError{-kPi, kPi};
const Universe kTibiaRate{0.0f, 3.0f};

float sum(const Memberships& m) { return m.degree[kN] + m.degree[kNu] + m.degree[kP]; }

TEST(FuzzyMemberships, PeakAtTheUniverseEndsAndCentre) {
  EXPECT_FLOAT_EQ(memberships(-kPi, kFemurError).degree[kN], 1.0f);
  EXPECT_FLOAT_EQ(memberships(0.0f, kFemurError).degree[kNu], 1.0f);
  EXPECT_FLOAT_EQ(memberships(kPi, kFemurError).degree[kP], 1.0f);
  EXPECT_FLOAT_EQ(memberships(1.5f, kTibiaRate).degree[kNu], 1.0f);
  EXPECT_FLOAT_EQ(memberships(0.0f, kTibiaRate).degree[kN], 1.0f);
}

TEST(FuzzyMemberships, AreTrianglesHalfwayBetweenPeaks) {
  const Memberships m = memberships(0.5f * kPi, kFemurError);
  EXPECT_FLOAT_EQ(m.degree[kNu], 0.5f);
  EXPECT_FLOAT_EQ(m.degree[kP], 0.5f);
  EXPECT_FLOAT_EQ(m.degree[kN], 0.0f);
  const Memberships t = memberships(0.75f, kTibiaRate);
  EXPECT_FLOAT_EQ(t.degree[kN], 0.5f);
  EXPECT_FLOAT_EQ(t.degree[kNu], 0.5f);
}

TEST(FuzzyMemberships, ShouldersSaturateBeyondTheUniverse) {
  EXPECT_FLOAT_EQ(memberships(-10.0f, kFemurError).degree[kN], 1.0f);
  EXPECT_FLOAT_EQ(memberships(10.0f, kFemurError).degree[kP], 1.0f);
  EXPECT_FLOAT_EQ(memberships(-1.0f, kTibiaRate).degree[kN], 1.0f);
}

TEST(FuzzyMemberships, AlwaysSumToOne) {
  for (int i = -400; i <= 400; ++i) {
    const float x = static_cast<float>(i) * 0.01f;
    EXPECT_NEAR(sum(memberships(x, kFemurError)), 1.0f, 1e-6f) << x;
    EXPECT_NEAR(sum(memberships(x, kTibiaRate)), 1.0f, 1e-6f) << x;
  }
}

TEST(FuzzyMemberships, NanInputOrEmptyUniverseFallBackToNull) {
  EXPECT_FLOAT_EQ(memberships(std::nanf(""), kFemurError).degree[kNu], 1.0f);
  EXPECT_FLOAT_EQ(memberships(1.0f, Universe{1.0f, 1.0f}).degree[kNu], 1.0f);
}

TEST(FuzzyRules, AreThePapersTable5) {
  // Rows e, columns de: N:[Nu,N,N], Nu:[P,Nu,P], P:[P,P,Nu].
  const Label expected[3][3] = {{kNu, kN, kN}, {kP, kNu, kP}, {kP, kP, kNu}};
  for (uint8_t e = 0; e < 3; ++e) {
    for (uint8_t de = 0; de < 3; ++de) {
      EXPECT_EQ(rule(static_cast<Label>(e), static_cast<Label>(de)), expected[e][de])
          << "e=" << int(e) << " de=" << int(de);
    }
  }
}

TEST(FuzzyInference, SingleFiredRuleGivesItsLevel) {
  const GainLevels levels{{1.0f, 2.0f, 4.0f}};
  const Memberships n{{1.0f, 0.0f, 0.0f}}, nu{{0.0f, 1.0f, 0.0f}}, p{{0.0f, 0.0f, 1.0f}};
  EXPECT_FLOAT_EQ(infer(nu, nu, levels), 2.0f);  // on target, steady: nominal
  EXPECT_FLOAT_EQ(infer(p, nu, levels), 4.0f);   // behind: high gain
  EXPECT_FLOAT_EQ(infer(n, nu, levels), 1.0f);   // ahead: low gain
  EXPECT_FLOAT_EQ(infer(nu, p, levels), 4.0f);   // error changing fast: damp
  EXPECT_FLOAT_EQ(infer(n, n, levels), 2.0f);
  EXPECT_FLOAT_EQ(infer(p, p, levels), 2.0f);
}

TEST(FuzzyInference, BlendsNeighbouringRulesByMinWeight) {
  const GainLevels levels{{1.0f, 2.0f, 4.0f}};
  // e half Nu half P, de fully Nu: rules (Nu,Nu)->Nu and (P,Nu)->P, each 0.5.
  const Memberships e{{0.0f, 0.5f, 0.5f}}, de{{0.0f, 1.0f, 0.0f}};
  EXPECT_FLOAT_EQ(infer(e, de, levels), 3.0f);
  // e 0.25 Nu / 0.75 P, de 0.5 N / 0.5 Nu:
  // (Nu,N)->P w .25, (Nu,Nu)->Nu w .25, (P,N)->P w .5, (P,Nu)->P w .5.
  const Memberships e2{{0.0f, 0.25f, 0.75f}}, de2{{0.5f, 0.5f, 0.0f}};
  EXPECT_FLOAT_EQ(infer(e2, de2, levels), (0.25f * 4.0f + 0.25f * 2.0f + 0.5f * 4.0f + 0.5f * 4.0f) / 1.5f);
}

TEST(FuzzyInference, StaysWithinTheGainLevels) {
  const GainLevels levels{{1.0f, 2.0f, 4.0f}};
  for (int i = -40; i <= 40; ++i) {
    for (int j = -40; j <= 40; ++j) {
      const float g = infer(memberships(static_cast<float>(i) * 0.1f, kFemurError),
                            memberships(static_cast<float>(j) * 0.05f, Universe{-0.5f * kPi, 0.5f * kPi}), levels);
      EXPECT_GE(g, 1.0f);
      EXPECT_LE(g, 4.0f);
    }
  }
}

}  // namespace
