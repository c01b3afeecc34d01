// Safety review L1: the supervisor's encoder checks must not overflow on
// wild counts (a broken decoder, a 32-bit wrap): the count step and the
// stall window were int32 subtractions, undefined behaviour for counts far
// apart. Built with ASan + UBSan and -fno-sanitize-recover (CMakeLists.txt:
// every fuzz/*.cpp), so any signed overflow aborts this test. Also checks
// that a wild step is always an encoder jump and loses the position.
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "safety/supervisor.hpp"

#define CHECK(cond)                                                         \
  do {                                                                      \
    if (!(cond)) {                                                          \
      std::fprintf(stderr, "%s:%d: invariant failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                         \
    }                                                                       \
  } while (0)

namespace {

struct Rng {
  uint64_t s;
  uint32_t next() {
    s ^= s << 13;
    s ^= s >> 7;
    s ^= s << 17;
    return static_cast<uint32_t>(s >> 16);
  }
};

int32_t wild(Rng& rng) {
  switch (rng.next() % 6) {
    case 0: return INT32_MIN;
    case 1: return INT32_MAX;
    case 2: return static_cast<int32_t>(rng.next());
    case 3: return -static_cast<int32_t>(rng.next() % 1000u);
    case 4: return static_cast<int32_t>(rng.next() % 1000u);
    default: return 0;
  }
}

}  // namespace

int main() {
  using namespace rehap;
  Rng rng{0x5afe7e11ull};
  size_t jumps = 0;
  for (int session = 0; session < 2000; ++session) {
    safety::Supervisor s;
    safety::SupervisorInput in;
    in.motors_enabled = (session & 1) != 0;
    int32_t last[hal::kLinkCount] = {0, 0};
    bool have = false;
    for (int k = 0; k < 50; ++k) {
      in.now_us += 2500u;
      for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
        in.link[i].count = wild(rng);
        in.link[i].duty = (rng.next() & 1u) ? 0.5f : -0.5f;  // pushing: the stall window runs
        in.link[i].measured_deg = 10.0f;
        in.link[i].reference_deg = 10.0f;
      }
      const bool was_latched = s.latched();
      const safety::FaultRecord& f = s.check(in);
      // A step of more than 3 counts (the default floor) in one period is a
      // jump; the first one latches unless something else already did.
      bool big = false;
      for (uint8_t i = 0; i < hal::kLinkCount; ++i) {
        const int64_t step = static_cast<int64_t>(in.link[i].count) - last[i];
        if (have && (step > 3 || step < -3)) big = true;
        last[i] = in.link[i].count;
      }
      if (big) {
        CHECK(!s.position_valid());
        if (!was_latched) CHECK(f.code == safety::FaultCode::kEncoderJump);
        ++jumps;
      }
      have = true;
    }
  }
  CHECK(jumps > 0);
  std::printf("fuzz_supervisor_counts: %zu wild steps, all jumps, no overflow\n", jumps);
  return 0;
}
