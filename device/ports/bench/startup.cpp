// Minimal Cortex-M3 start-up for the bare-metal bench images: the vector
// table, a reset handler that prepares memory the way the C++ core expects
// (.data copied from flash, .bss zeroed, static constructors run), and the
// few runtime hooks a heap-free, exception-free core still references.
#include <cstddef>
#include <cstdint>

extern "C" {
// From the linker script.
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void (*__init_array_start[])();
extern void (*__init_array_end[])();

// The program's main(), under another name: C++ forbids calling main.
int app_main() __asm__("main");
void Reset_Handler();
void Default_Handler();

// Static objects register their destructors with __cxa_atexit. Firmware
// never exits, so registration is a no-op: it keeps newlib's atexit list
// (and its heap use) out of the image.
void* __dso_handle = nullptr;
int __cxa_atexit(void (*)(void*), void*, void*) { return 0; }

// Pure virtual called (a bug): stop here, the watchdog or debugger sees it.
void __cxa_pure_virtual() {
  for (;;) {
  }
}
}

// The core never allocates. The deleting destructors of its interfaces
// still reference operator delete; defining it here keeps malloc and free
// out of the image, and a call would be a bug.
void operator delete(void*) noexcept { Default_Handler(); }
void operator delete(void*, size_t) noexcept { Default_Handler(); }

namespace {

using Vector = void (*)();

// Cortex-M3 core vectors; the bench needs no peripheral interrupt.
__attribute__((section(".isr_vector"), used)) const Vector kVectors[16] = {
    reinterpret_cast<Vector>(&_estack),
    Reset_Handler,
    Default_Handler,  // NMI
    Default_Handler,  // HardFault
    Default_Handler,  // MemManage
    Default_Handler,  // BusFault
    Default_Handler,  // UsageFault
    nullptr, nullptr, nullptr, nullptr,
    Default_Handler,  // SVCall
    Default_Handler,  // DebugMon
    nullptr,
    Default_Handler,  // PendSV
    Default_Handler,  // SysTick
};

}  // namespace

extern "C" void Reset_Handler() {
  for (uint32_t *src = &_sidata, *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
  for (uint32_t* dst = &_sbss; dst < &_ebss;) *dst++ = 0u;
  for (auto** ctor = __init_array_start; ctor < __init_array_end; ++ctor) (*ctor)();
  app_main();
  for (;;) {
  }
}

extern "C" void Default_Handler() {
  for (;;) {
  }
}
