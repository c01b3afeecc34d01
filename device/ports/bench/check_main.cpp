// The firmware-check image: instantiates the core on the bench HAL so the
// linker keeps (and the check inspects) everything the firmware would run.
// Inputs are volatile, so nothing is folded away. Never run: it only has to
// link for the SAM3X8E and be free of double-precision arithmetic.
#include "bench_hal.hpp"
#include "control_tasks.hpp"

#if __has_include("device/device.hpp") && !defined(REHAP_CHECK_NO_DEVICE)
#include "device/device.hpp"
#define REHAP_CHECK_HAS_DEVICE 1
// The Device lives in rehap::device; name it rehap::Device either way.
namespace rehap::device {}
namespace rehap {
using namespace rehap::device;
}
#endif

namespace {

rehap::bench::BenchClock clock_;
rehap::bench::BenchEncoders encoders_;
rehap::bench::BenchMotors motors_;
rehap::bench::BenchLink link_;
rehap::bench::BenchWatchdog watchdog_;
rehap::bench::ControlTasks control_(clock_, encoders_, motors_, link_);
volatile uint8_t which_controller_ = 1;

#ifdef REHAP_CHECK_HAS_DEVICE
rehap::Device device_(clock_, encoders_, motors_, link_, watchdog_, 0x1234u);
#endif

}  // namespace

int main() {
  control_.setup(static_cast<rehap::control::ControllerKind>(which_controller_), 100000u);
#ifdef REHAP_CHECK_HAS_DEVICE
  device_.start();
#endif
  for (;;) {
    control_.table().poll();
    if (control_.table().all_deadlines_met()) watchdog_.kick();
#ifdef REHAP_CHECK_HAS_DEVICE
    device_.poll();
#endif
    clock_.now = clock_.now + 10u;
  }
}
