// Bare-metal start-up for qemu's mps2-an385 (Cortex-M3): vector table, reset handler (copy
// .data, zero .bss, run constructors, main, exit), semihosting output and exit (bkpt 0xAB).
#include <cstdint>

#include "platform.hpp"  // timing::write, timing::exit

extern "C" {
extern std::uint32_t __data_load, __data_start, __data_end, __bss_start, __bss_end, __stack_top;
extern void (*__init_array_start[])(), (*__init_array_end[])();
int main();
[[noreturn]] void reset_handler();
[[noreturn]] void fault_handler();
}

namespace {
// ARM semihosting call: operation in r0, argument block in r1, result in r0.
int semihost(int op, const void* arg) {
    register int r0 asm("r0") = op;
    register const void* r1 asm("r1") = arg;
    asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}
constexpr int kSysWrite0 = 0x04;
constexpr int kSysExit = 0x18;
constexpr std::uint32_t kApplicationExit = 0x20026;  // ADP_Stopped_ApplicationExit
}  // namespace

namespace timing {
void write(const char* s) { semihost(kSysWrite0, s); }

[[noreturn]] void exit(int code) {
    // The 32-bit semihosting SYS_EXIT takes the reason itself in r1; qemu exits with 0 for
    // ApplicationExit and 1 for any other reason, so a failure is reported as a run-time error.
    semihost(kSysExit, reinterpret_cast<const void*>(code == 0 ? kApplicationExit : 0x20023));
    for (;;) {
    }
}
}  // namespace timing

extern "C" [[noreturn]] void reset_handler() {
    for (std::uint32_t *s = &__data_load, *d = &__data_start; d < &__data_end;) *d++ = *s++;
    for (std::uint32_t* d = &__bss_start; d < &__bss_end;) *d++ = 0;
    for (auto f = __init_array_start; f < __init_array_end; ++f) (*f)();
    timing::exit(main());
}

extern "C" [[noreturn]] void fault_handler() {
    timing::write("fault\n");
    timing::exit(3);
}

// Initial stack pointer, reset, then NMI and the faults (HardFault … UsageFault).
__attribute__((section(".vectors"), used)) const void* const vector_table[16] = {
    &__stack_top,
    reinterpret_cast<const void*>(&reset_handler),
    reinterpret_cast<const void*>(&fault_handler),
    reinterpret_cast<const void*>(&fault_handler),
    reinterpret_cast<const void*>(&fault_handler),
    reinterpret_cast<const void*>(&fault_handler),
    reinterpret_cast<const void*>(&fault_handler),
};
