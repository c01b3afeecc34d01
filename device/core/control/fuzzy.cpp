// The paper's fuzzy inference; see fuzzy.hpp.
#include "control/fuzzy.hpp"

#include "control/units.hpp"

namespace rehap::control::fuzzy {

namespace {

// Table 5, rows e, columns de.
constexpr Label kRules[kLabelCount][kLabelCount] = {
    {kNu, kN, kN},   // e = N
    {kP, kNu, kP},   // e = Nu
    {kP, kP, kNu},   // e = P
};

}  // namespace

Memberships memberships(float x, const Universe& universe) {
  Memberships m{{0.0f, 0.0f, 0.0f}};
  const float centre = 0.5f * (universe.lo + universe.hi);
  const float half = 0.5f * (universe.hi - universe.lo);
  if (!is_positive_finite(half) || is_nan(x)) {
    // A degenerate universe or a NaN input: nothing to discriminate, use
    // the nominal gains rather than poison the output.
    m.degree[kNu] = 1.0f;
    return m;
  }
  if (le_f(x, universe.lo)) {
    m.degree[kN] = 1.0f;
  } else if (ge_f(x, universe.hi)) {
    m.degree[kP] = 1.0f;
  } else if (lt_f(x, centre)) {
    const float n = (centre - x) / half;
    m.degree[kN] = n;
    m.degree[kNu] = 1.0f - n;
  } else {
    const float p = (x - centre) / half;
    m.degree[kP] = p;
    m.degree[kNu] = 1.0f - p;
  }
  return m;
}

Label rule(Label e, Label de) { return kRules[e][de]; }

GainPair infer_pair(const Memberships& e, const Memberships& de, const GainLevels& first,
                    const GainLevels& second) {
  float weighted_first = 0.0f;
  float weighted_second = 0.0f;
  float total = 0.0f;
  for (uint8_t i = 0; i < kLabelCount; ++i) {
    if (!is_positive(e.degree[i])) continue;  // at most two labels fire per input
    for (uint8_t j = 0; j < kLabelCount; ++j) {
      if (!is_positive(de.degree[j])) continue;
      const float w = min_f(e.degree[i], de.degree[j]);
      const Label out = kRules[i][j];
      weighted_first += w * first.level[out];
      weighted_second += w * second.level[out];
      total += w;
    }
  }
  if (!is_positive(total)) return {first.level[kNu], second.level[kNu]};
  const float inv_total = 1.0f / total;
  return {weighted_first * inv_total, weighted_second * inv_total};
}

float infer(const Memberships& e, const Memberships& de, const GainLevels& levels) {
  return infer_pair(e, de, levels, levels).first;
}

}  // namespace rehap::control::fuzzy
