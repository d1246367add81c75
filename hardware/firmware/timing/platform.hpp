// What the timing run needs from its platform: text out, exit, and a tick counter.
// Cortex-M3 under qemu (mps2-an385): semihosting (startup.cpp) and the CMSDK APB timer 0;
// the host build (host.cpp): stdio, and no ticks.
#pragma once
#include <cstdint>

namespace timing {

void write(const char* s);
[[noreturn]] void exit(int code);

#if defined(__arm__)
// CMSDK APB timer 0 (mps2-an385: 0x40000000), a 32-bit down counter at the 25 MHz system clock.
// Under `qemu -icount shift=0` one instruction advances the virtual clock by 1 ns, so one tick
// is 40 instructions (checked at run time against a loop of known length: see main.cpp).
struct CmsdkTimer {
    volatile std::uint32_t ctrl, value, reload, intstatus;
};
inline CmsdkTimer& timer0() { return *reinterpret_cast<CmsdkTimer*>(0x40000000u); }
inline void timer_start() {
    timer0().ctrl = 0;
    timer0().reload = 0xFFFFFFFFu;
    timer0().value = 0xFFFFFFFFu;
    timer0().ctrl = 1;  // enable, no interrupt
}
inline std::uint32_t timer_now() { return 0xFFFFFFFFu - timer0().value; }  // counts up
constexpr bool kHasTimer = true;
#else
inline void timer_start() {}
inline std::uint32_t timer_now() { return 0; }
constexpr bool kHasTimer = false;
#endif

}  // namespace timing
