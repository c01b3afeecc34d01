// The paper's fuzzy inference (§3.1, Fig. 14, Tables 3 and 5), as pure
// functions so each piece can be tested alone.
//
// Memberships: three triangles N / Nu / P over an input's universe
// [lo, hi] (the paper's Table 3 "range"): N peaks at lo, Nu at the centre,
// P at hi, each reaching zero at its neighbour's peak. N and P are shoulders
// (stay 1 beyond the universe), so the three always sum to 1.
//
// Rules (Table 5, rows = position error e, columns = error rate de):
//
//            de: N    Nu   P
//      e = N     Nu   N    N
//      e = Nu    P    Nu   P
//      e = P     P    P    Nu
//
// The output labels schedule the PD gains: each label stands for one gain
// level (N = low, Nu = nominal, P = high; Fig. 14 gives only "the maximum
// value for both PD"). The gain is the weighted mean of the fired rules'
// levels, with min for AND (a zero-order Sugeno system, the usual choice of
// Ross [14] for gain scheduling). Read this way the table is coherent on the
// plant: a link behind its reference (e = P, it must be lifted against
// gravity) gets high gains, one ahead of it (e = N, gravity helps) low
// gains, and a fast-changing error near the target (e = Nu, de = N or P)
// high gains to damp it.
#pragma once

#include <cstdint>

namespace rehap::control::fuzzy {

enum Label : uint8_t { kN = 0, kNu = 1, kP = 2 };
constexpr uint8_t kLabelCount = 3;

// An input's universe: the triangles' outer peaks.
struct Universe {
  float lo;
  float hi;
};

struct Memberships {
  float degree[kLabelCount];  // indexed by Label; sums to 1
};

// Membership degrees of x in N, Nu and P over `universe`.
Memberships memberships(float x, const Universe& universe);

// Table 5: the output label of rule (e, de).
Label rule(Label e, Label de);

// One gain level per output label.
struct GainLevels {
  float level[kLabelCount];  // indexed by Label
};

// Fires all nine rules and defuzzifies: sum(w * level) / sum(w) with
// w = min(mu_e, mu_de). Memberships that sum to 1 give sum(w) > 0 always.
float infer(const Memberships& e, const Memberships& de, const GainLevels& levels);

// The same rules fired once for two gains (kp and kv share Table 5): the
// rule weights are computed once, which halves the cost on the M3.
struct GainPair {
  float first;
  float second;
};
GainPair infer_pair(const Memberships& e, const Memberships& de, const GainLevels& first,
                    const GainLevels& second);

}  // namespace rehap::control::fuzzy
