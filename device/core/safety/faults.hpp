// The device's fault codes. The list is defined once, in faults.json beside
// this file (Python reads it; tests/test_safety_faults.cpp fails the build's
// tests if this header and the JSON disagree); device/FAULTS.md is the
// prose spec with each threshold and the reason for it.
//
// Codes travel as uint16 in state reports and fault events; a code is never
// renumbered or reused. Every fault cuts the motors (MotorOutput::disable)
// within one PD period and latches until the host sends clear-fault, which
// is refused while the cause persists and then leaves the device LOCKED.
#pragma once

#include <cstdint>

namespace rehap::safety {

enum class FaultCode : uint16_t {
  kNone = 0,
  kEmergencyStop = 1,
  kHardEnvelope = 2,
  kSoftLimit = 3,
  kOverspeed = 4,
  kFollowingError = 5,
  kStall = 6,
  kEncoderQuadrature = 7,
  kEncoderJump = 8,
  kRunaway = 9,
  kTaskOverrun = 10,
  kHostSilence = 11,
  kInternal = 12,
};

// One past the largest code: for tables indexed by code.
constexpr uint16_t kFaultCodeCount = 13;

// The snake_case name from faults.json ("following_error"); "unknown" for a
// code not in the list.
const char* fault_name(FaultCode code);

// Which link a fault concerns, when it concerns one.
constexpr uint8_t kNoLink = 0xFF;

// A latched fault with what tripped it: the link (0 femur, 1 tibia or
// kNoLink) and the measured value that crossed the threshold (degrees,
// deg/s, duty or milliseconds, as the fault's threshold is stated).
struct FaultRecord {
  FaultCode code = FaultCode::kNone;
  uint8_t link = kNoLink;
  float value = 0.0f;
  uint32_t time_us = 0;
};

}  // namespace rehap::safety
