// The device's states (DESIGN §6). BOOT -> LOCKED -> IDLE <-> RUNNING <-> HELD;
// FAULT from anywhere, latched until the host clears it (and then LOCKED,
// never straight back to motion). The numeric values are on the wire.
//
// The motors may be driven only in IDLE, RUNNING and HELD; in BOOT, LOCKED
// and FAULT the PD task calls MotorOutput::disable() every period. Which
// command leads where, and every refusal: state_machine.hpp and README.md
// beside this file.
#pragma once

#include <cstdint>

namespace rehap {

enum class DeviceState : uint8_t {
  kBoot = 0,     // motors off, hardware starting
  kLocked = 1,   // alive, motors off; needs configure + unlock before motion
  kIdle = 2,     // configured and holding position, queue empty
  kRunning = 3,  // executing queued segments
  kHeld = 4,     // decelerated and holding mid-job; resume or cancel
  kFault = 5,    // motors off, latched until clear-fault
};

}  // namespace rehap
