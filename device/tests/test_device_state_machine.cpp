// The state machine alone: every transition, every refusal.
#include <gtest/gtest.h>

#include "device/state_machine.hpp"

namespace rehap::device {
namespace {

StateMachine idle() {
  StateMachine m;
  m.boot_complete();
  EXPECT_EQ(m.unlock(true, true), Refusal::kNone);
  return m;
}

StateMachine running() {
  StateMachine m = idle();
  EXPECT_EQ(m.begin_run(), Refusal::kNone);
  return m;
}

TEST(StateMachine, StartsInBootWithMotorsForbidden) {
  StateMachine m;
  EXPECT_EQ(m.state(), DeviceState::kBoot);
  EXPECT_FALSE(m.motors_allowed());
  EXPECT_FALSE(m.accepts_segments());
}

TEST(StateMachine, BootLeadsToLockedNotToMotion) {
  StateMachine m;
  m.boot_complete();
  EXPECT_EQ(m.state(), DeviceState::kLocked);
  EXPECT_FALSE(m.motors_allowed());
  EXPECT_TRUE(m.accepts_configuration());
}

TEST(StateMachine, UnlockNeedsAConfiguration) {
  StateMachine m;
  m.boot_complete();
  EXPECT_EQ(m.unlock(false, true), Refusal::kNotConfigured);
  EXPECT_EQ(m.state(), DeviceState::kLocked);
}

TEST(StateMachine, UnlockNeedsTheLegInsideItsLimits) {
  StateMachine m;
  m.boot_complete();
  EXPECT_EQ(m.unlock(true, false), Refusal::kOutsideLimits);
  EXPECT_EQ(m.state(), DeviceState::kLocked);
}

TEST(StateMachine, UnlockIsOnlyForLocked) {
  StateMachine boot;
  EXPECT_EQ(boot.unlock(true, true), Refusal::kWrongState);
  StateMachine m = idle();
  EXPECT_EQ(m.unlock(true, true), Refusal::kWrongState);
}

TEST(StateMachine, UnlockedIdleDrivesMotorsAndTakesSegments) {
  StateMachine m = idle();
  EXPECT_EQ(m.state(), DeviceState::kIdle);
  EXPECT_TRUE(m.motors_allowed());
  EXPECT_TRUE(m.accepts_segments());
  EXPECT_TRUE(m.accepts_configuration());
}

TEST(StateMachine, IdleRunsAndReturnsToIdleWhenTheQueueRunsOut) {
  StateMachine m = running();
  EXPECT_EQ(m.state(), DeviceState::kRunning);
  EXPECT_FALSE(m.accepts_configuration());
  m.run_finished();
  EXPECT_EQ(m.state(), DeviceState::kIdle);
}

TEST(StateMachine, BeginRunOnlyFromIdle) {
  StateMachine m;
  m.boot_complete();
  EXPECT_EQ(m.begin_run(), Refusal::kWrongState);
  StateMachine r = running();
  EXPECT_EQ(r.begin_run(), Refusal::kWrongState);
}

TEST(StateMachine, HoldAndResume) {
  StateMachine m = running();
  m.hold();
  EXPECT_EQ(m.state(), DeviceState::kHeld);
  EXPECT_TRUE(m.accepts_segments());
  EXPECT_EQ(m.resume(true), Refusal::kNone);
  EXPECT_EQ(m.state(), DeviceState::kRunning);
}

TEST(StateMachine, ResumeWithNothingLeftEndsIdle) {
  StateMachine m = running();
  m.hold();
  EXPECT_EQ(m.resume(false), Refusal::kNone);
  EXPECT_EQ(m.state(), DeviceState::kIdle);
}

TEST(StateMachine, ResumeOutsideHeldIsRefused) {
  StateMachine m = idle();
  EXPECT_EQ(m.resume(true), Refusal::kWrongState);
  StateMachine r = running();
  EXPECT_EQ(r.resume(true), Refusal::kWrongState);
}

TEST(StateMachine, HoldIsNeverRefusedAndChangesNothingWithoutMotion) {
  StateMachine m;
  m.boot_complete();
  m.hold();
  EXPECT_EQ(m.state(), DeviceState::kLocked);
  StateMachine i = idle();
  i.hold();
  EXPECT_EQ(i.state(), DeviceState::kIdle);
}

TEST(StateMachine, CancelHoldsThenCompletesToIdle) {
  StateMachine m = running();
  m.cancel();
  EXPECT_EQ(m.state(), DeviceState::kHeld);
  EXPECT_TRUE(m.cancel_pending());
  EXPECT_FALSE(m.accepts_segments()) << "segments during a cancel would be flushed";
  EXPECT_EQ(m.resume(true), Refusal::kBusy);
  m.cancel_complete();
  EXPECT_EQ(m.state(), DeviceState::kIdle);
  EXPECT_FALSE(m.cancel_pending());
}

TEST(StateMachine, CancelFromHeld) {
  StateMachine m = running();
  m.hold();
  m.cancel();
  m.cancel_complete();
  EXPECT_EQ(m.state(), DeviceState::kIdle);
}

TEST(StateMachine, FaultFromEveryStateAndLatched) {
  for (int start = 0; start < 5; ++start) {
    StateMachine m;
    if (start >= 1) m.boot_complete();
    if (start >= 2) {
      ASSERT_EQ(m.unlock(true, true), Refusal::kNone);
    }
    if (start >= 3) {
      ASSERT_EQ(m.begin_run(), Refusal::kNone);
    }
    if (start >= 4) m.hold();
    m.fault();
    EXPECT_EQ(m.state(), DeviceState::kFault);
    EXPECT_FALSE(m.motors_allowed());
    EXPECT_FALSE(m.accepts_segments());
    // Nothing but clear-fault leaves FAULT.
    m.boot_complete();
    m.hold();
    m.cancel();
    m.run_finished();
    EXPECT_EQ(m.unlock(true, true), Refusal::kWrongState);
    EXPECT_EQ(m.resume(true), Refusal::kWrongState);
    EXPECT_EQ(m.begin_run(), Refusal::kWrongState);
    EXPECT_EQ(m.state(), DeviceState::kFault);
  }
}

TEST(StateMachine, FaultDropsAPendingCancel) {
  StateMachine m = running();
  m.cancel();
  m.fault();
  EXPECT_FALSE(m.cancel_pending());
}

TEST(StateMachine, ClearFaultIsRefusedWhileTheCausePersists) {
  StateMachine m = running();
  m.fault();
  EXPECT_EQ(m.clear_fault(true), Refusal::kCausePersists);
  EXPECT_EQ(m.state(), DeviceState::kFault);
}

TEST(StateMachine, ClearFaultLeadsToLockedNeverToMotion) {
  StateMachine m = running();
  m.fault();
  EXPECT_EQ(m.clear_fault(false), Refusal::kNone);
  EXPECT_EQ(m.state(), DeviceState::kLocked);
  EXPECT_FALSE(m.motors_allowed());
}

TEST(StateMachine, ClearFaultOutsideFaultIsRefused) {
  StateMachine m = idle();
  EXPECT_EQ(m.clear_fault(false), Refusal::kWrongState);
}

TEST(StateMachine, NamesForLogs) {
  EXPECT_STREQ(state_name(DeviceState::kHeld), "held");
  EXPECT_STREQ(refusal_name(Refusal::kCausePersists), "cause_persists");
}

}  // namespace
}  // namespace rehap::device
