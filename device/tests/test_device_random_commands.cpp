// Thousands of random but well-formed host commands against a Device with a
// plant: whatever the order, the safety invariants hold at every step.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "host_rig.hpp"

namespace rehap {
namespace {

using host::HostRig;

bool motors_may_run(DeviceState s) {
  return s == DeviceState::kIdle || s == DeviceState::kRunning || s == DeviceState::kHeld;
}

class DeviceRandomCommands : public ::testing::TestWithParam<uint32_t> {};

TEST_P(DeviceRandomCommands, SafetyInvariantsHoldWhateverTheHostSends) {
  constexpr float kMin = 5.0f;
  constexpr float kMax = 80.0f;
  std::mt19937 rng(GetParam());
  std::uniform_real_distribution<float> angle(kMin - 3.0f, kMax + 3.0f);
  std::uniform_int_distribution<int> pick(0, 39);
  std::uniform_int_distribution<uint32_t> duration(1, 12000);

  HostRig rig;
  rig.plant.link(hal::Link::kFemur).angle_deg = 30.0f;
  rig.plant.link(hal::Link::kTibia).angle_deg = 40.0f;
  rig.start();
  uint32_t crc = rig.configure(kMin, kMax, 10.0f, 0.5f);
  uint32_t next_id = 1;
  uint32_t went_locked_after_fault = 0;
  DeviceState previous = rig.device.state();

  for (int step = 0; step < 1000; ++step) {
    switch (pick(rng)) {
      case 0: crc = rig.configure(kMin, kMax, 10.0f, 0.5f); break;
      case 1: {
        protocol::Unlock u;
        u.config_crc = crc;
        rig.host.send(u);
        rig.sync_anchor();
        break;
      }
      case 2: case 3: case 4: case 11: case 12: case 13: case 14: case 15: {
        // Mostly continuous segments at a legal speed, some nonsense ones.
        if (rig.device.queue().empty() || pick(rng) < 4) rig.sync_anchor();
        const float femur = angle(rng);
        const float tibia = angle(rng);
        const float delta = std::fmax(std::fabs(femur - rig.anchor_deg(hal::Link::kFemur)),
                                      std::fabs(tibia - rig.anchor_deg(hal::Link::kTibia)));
        const uint32_t legal_ms = static_cast<uint32_t>(delta * 2.61f / 10.0f * 1000.0f) + 1;
        rig.queue_move(next_id++, pick(rng) < 6 ? duration(rng) : legal_ms, femur, tibia);
        break;
      }
      case 5: rig.host.send(protocol::Hold{}); break;
      case 6: case 16: case 17: rig.host.send(protocol::Resume{}); break;
      case 18:
        if (pick(rng) < 8) rig.host.send(protocol::Estop{});  // rarely
        break;
      case 7: rig.host.send(protocol::Cancel{}); break;
      case 8: rig.host.send(protocol::Discomfort{}); break;
      case 9: {
        protocol::ClearFault c;
        c.fault_code = static_cast<uint16_t>(rig.device.fault().code);
        rig.host.send(c);
        break;
      }
      case 10: rig.host.send(protocol::IdentifyRequest{}); break;
      default: break;  // just let time pass
    }
    for (int t = 0; t < 400; ++t) {
      rig.advance_us(HostRig::kStepUs * 10);
      const DeviceState s = rig.device.state();
      ASSERT_TRUE(!rig.motor.enabled() || motors_may_run(s)) << "motors on in state " << int(s);
      if (previous == DeviceState::kFault && s != DeviceState::kFault) {
        ASSERT_EQ(s, DeviceState::kLocked) << "a fault clears only to LOCKED";
        ++went_locked_after_fault;
      }
      if (previous == DeviceState::kLocked) {
        ASSERT_TRUE(s == DeviceState::kLocked || s == DeviceState::kIdle || s == DeviceState::kFault);
      }
      previous = s;
      for (hal::Link l : {hal::Link::kFemur, hal::Link::kTibia}) {
        const float ref = rig.device.reference_deg(l);
        ASSERT_TRUE(std::isfinite(ref));
        ASSERT_TRUE(std::isfinite(rig.device.duty(l)));
        if (motors_may_run(s)) {
          ASSERT_GE(ref, kMin - 1e-3f) << "reference below the soft limit";
          ASSERT_LE(ref, kMax + 1e-3f) << "reference above the soft limit";
        }
        ASSERT_GE(rig.plant.link(l).angle_deg, kMin - 3.0f) << "the leg left its range";
        ASSERT_LE(rig.plant.link(l).angle_deg, kMax + 3.0f) << "the leg left its range";
      }
    }
  }
  for (const auto& f : rig.host.faults) {
    EXPECT_EQ(f.fault_code, static_cast<uint16_t>(safety::FaultCode::kEmergencyStop))
        << "a well-formed host and a healthy plant never trip anything but its e-stops";
  }
  // The run exercised the interesting parts (segments completing, faults
  // cleared, vary by seed; these never do).
  std::printf("completed %zu rejected %zu resistances %zu faults %zu cleared %u\n",
              rig.host.completed.size(), rig.host.rejected.size(), rig.host.resistances.size(),
              rig.host.faults.size(), went_locked_after_fault);
  EXPECT_GT(rig.host.rejected.size(), 50u);
  EXPECT_GT(rig.host.resistances.size(), 5u);
}

INSTANTIATE_TEST_SUITE_P(Seeds, DeviceRandomCommands,
                         ::testing::Values(20261214u, 2u, 3u, 5u));

}  // namespace
}  // namespace rehap
