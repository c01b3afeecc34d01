// Names of the fault codes, as in faults.json (checked by the tests).
#include "safety/faults.hpp"

namespace rehap::safety {

const char* fault_name(FaultCode code) {
  switch (code) {
    case FaultCode::kNone: return "none";
    case FaultCode::kEmergencyStop: return "emergency_stop";
    case FaultCode::kHardEnvelope: return "hard_envelope";
    case FaultCode::kSoftLimit: return "soft_limit";
    case FaultCode::kOverspeed: return "overspeed";
    case FaultCode::kFollowingError: return "following_error";
    case FaultCode::kStall: return "stall";
    case FaultCode::kEncoderQuadrature: return "encoder_quadrature";
    case FaultCode::kEncoderJump: return "encoder_jump";
    case FaultCode::kRunaway: return "runaway";
    case FaultCode::kTaskOverrun: return "task_overrun";
    case FaultCode::kHostSilence: return "host_silence";
    case FaultCode::kInternal: return "internal";
  }
  return "unknown";
}

}  // namespace rehap::safety
