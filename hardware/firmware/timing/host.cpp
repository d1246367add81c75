// The host side of platform.hpp: stdio and std::exit (no ticks), for the host build of main.cpp
// whose printed outputs the qemu run is compared with.
#include <cstdio>
#include <cstdlib>

#include "platform.hpp"

namespace timing {
void write(const char* s) { std::fputs(s, stdout); }
[[noreturn]] void exit(int code) {
    std::fflush(stdout);
    std::exit(code);
}
}  // namespace timing
