// Text output of the timing runs without printf (no float formatting in newlib-nano's printf,
// and none needed): a line builder for strings, integers and the exact bits of a double.
#pragma once
#include <cstdint>

#include "platform.hpp"

namespace timing {

struct Line {
    char buf[192];
    char* p = buf;

    Line& s(const char* str) {
        while (*str && p < buf + sizeof buf - 1) *p++ = *str++;
        return *this;
    }
    Line& u(std::uint32_t v) {
        char tmp[10];
        int n = 0;
        do tmp[n++] = char('0' + v % 10);
        while (v /= 10);
        while (n && p < buf + sizeof buf - 1) *p++ = tmp[--n];
        return *this;
    }
    Line& i(std::int32_t v) {
        if (v < 0) s("-");
        return u(v < 0 ? 0u - std::uint32_t(v) : std::uint32_t(v));
    }
    // The 16 hex digits of the IEEE-754 bits (exact: parsed back bit for bit).
    Line& hex(double x) {
        std::uint64_t b;
        __builtin_memcpy(&b, &x, sizeof b);
        for (int k = 60; k >= 0 && p < buf + sizeof buf - 1; k -= 4)
            *p++ = "0123456789abcdef"[(b >> k) & 0xF];
        return *this;
    }
    void flush() {
        *p = 0;
        write(buf);
        p = buf;
    }
};

// Timer ticks of a loop of 2n + 2 instructions (mov, then subs/bne n times; the timer reads'
// own instructions are not cancelled exactly, which 2·10⁶ instructions make negligible).
inline std::uint32_t calibrate(std::uint32_t n) {
#if defined(__arm__)
    const std::uint32_t t0 = timer_now();
    asm volatile(
        "mov r0, %0\n"
        "1: subs r0, r0, #1\n"
        "bne 1b\n"
        :
        : "r"(n)
        : "r0", "cc");
    return timer_now() - t0;
#else
    (void)n;
    return 0;
#endif
}

}  // namespace timing
