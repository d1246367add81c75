// The timing run: controllers (scalar × weighted-sum variant) over the deterministic scenario,
// each for kSteps steps per configuration (block, H), printing every output as the hex bits of
// a double and, on the Cortex-M3 under qemu -icount, the timer ticks of each step.
//
// Lines: "run <variant> <scalar> <block> <H> <dt>", then "o <i> <pwm> <qdd_des> <angle>
// <status> <ticks>" per step, then "t <ticks over all steps> <ticks over the steady steps>
// <steady steps> <max ticks of a step>"; "calib <ticks> <instructions>" for a loop of known
// length; "end". The weighted sum costs most once the 350-slot ring is full: steps ≥ 350 are
// the steady ones.
#include <cstddef>
#include <cstdint>

#include "../core/controller.hpp"
#include "platform.hpp"
#include "scenario.hpp"

namespace {

constexpr int kSteps = 400;
constexpr int kSteady = 350;

char* put(char* p, const char* s) {
    while (*s) *p++ = *s++;
    return p;
}
char* put_u(char* p, std::uint32_t v) {
    char tmp[10];
    int n = 0;
    do tmp[n++] = char('0' + v % 10); while (v /= 10);
    while (n) *p++ = tmp[--n];
    return p;
}
char* put_i(char* p, std::int32_t v) {
    if (v < 0) *p++ = '-';
    return put_u(p, v < 0 ? 0u - std::uint32_t(v) : std::uint32_t(v));
}
char* put_hex(char* p, double x) {
    std::uint64_t b;
    __builtin_memcpy(&b, &x, sizeof b);
    for (int k = 60; k >= 0; k -= 4) *p++ = "0123456789abcdef"[(b >> k) & 0xF];
    return p;
}

template <typename T>
fpic::ControllerParams<T> params(int block, int H) {
    fpic::ControllerParams<T> p{};
    p.block = block;
    p.deformation = fpic::kDeformRotation;
    p.dt = T(block == fpic::kBlockWSPD ? 0.004 : 0.0015);
    p.Lambda = T(block == fpic::kBlockWSPD ? 25 : 15);
    p.lam = T(95);
    p.p = T(1);
    p.eps = T(0.1);
    p.H = H;
    p.lambda_a = T(1);
    p.R = T(1e6);
    p.qdd_max = T(255);
    p.eps_rot = T(1e-12);
    p.ramp_steps = T(0);
    p.f_c = T(15);
    p.resolution = T(timing::kResolution);
    p.pwm_limit = T(255);
    return p;
}

template <typename Ctl, typename T>
void run(Ctl& ctl, const char* variant, const char* scalar, int block, int H) {
    char line[160];
    char* p = put(line, "run ");
    p = put(put(put(put(p, variant), " "), scalar), block == fpic::kBlockWSPD ? " wspd " : " pid ");
    p = put(put_hex(put(put_i(p, H), " "), block == fpic::kBlockWSPD ? 0.004 : 0.0015), "\n");
    *p = 0;
    timing::write(line);
    if (!ctl.configure(params<T>(block, H))) {
        timing::write("configure failed\n");
        timing::exit(2);
    }
    timing::Scenario sc(double(ctl.prm.dt));
    std::uint32_t total = 0, steady = 0, worst = 0;
    for (int i = 0; i < kSteps; ++i) {
        const timing::Input in = sc.at(i);
        const std::uint32_t t0 = timing::timer_now();
        const fpic::ControllerOutput<T> o =
            ctl.step_count(in.count, T(in.nom.q), T(in.nom.qd), T(in.nom.qdd), i == 0);
        const std::uint32_t ticks = timing::timer_now() - t0;
        total += ticks;
        if (i >= kSteady) steady += ticks;
        if (ticks > worst) worst = ticks;
        p = put_i(put(line, "o "), i);
        const T values[3] = {o.pwm, o.qdd_des, o.angle};
        for (const T v : values) p = put_hex(put(p, " "), double(v));
        p = put(put_u(put(put_i(put(p, " "), o.status), " "), ticks), "\n");
        *p = 0;
        timing::write(line);
    }
    p = put_u(put(line, "t "), total);
    p = put_u(put(p, " "), steady);
    p = put_u(put(p, " "), std::uint32_t(kSteps - kSteady));
    p = put(put_u(put(p, " "), worst), "\n");
    *p = 0;
    timing::write(line);
}

// A loop of 2n + 2 instructions (mov, then subs/bne n times, the last bne not taken; plus the
// timer read's own instructions, which the difference of two reads cancels only in part).
std::uint32_t calibrate(std::uint32_t n) {
#if defined(__arm__)
    const std::uint32_t t0 = timing::timer_now();
    asm volatile(
        "mov r0, %0\n"
        "1: subs r0, r0, #1\n"
        "bne 1b\n"
        :
        : "r"(n)
        : "r0", "cc");
    return timing::timer_now() - t0;
#else
    (void)n;
    return 0;
#endif
}

fpic::Controller<float> g_f;
fpic::Controller<double> g_d;
fpic::FixedSumController<float> g_xf;
fpic::FixedSumController<double> g_xd;

}  // namespace

int main() {
    timing::timer_start();
    const int configs[][2] = {
        {fpic::kBlockWSPD, 350}, {fpic::kBlockWSPD, 40}, {fpic::kBlockPID, 350}};
    for (const auto& c : configs) {
        run<fpic::Controller<float>, float>(g_f, "reference", "float", c[0], c[1]);
        run<fpic::Controller<double>, double>(g_d, "reference", "double", c[0], c[1]);
        run<fpic::FixedSumController<float>, float>(g_xf, "fixed", "float", c[0], c[1]);
        run<fpic::FixedSumController<double>, double>(g_xd, "fixed", "double", c[0], c[1]);
    }
    const std::uint32_t n = 1000000;
    char line[64];
    char* p = put_u(put(line, "calib "), calibrate(n));
    p = put(put_u(put(p, " "), 2 * n + 2), "\n");
    *p = 0;
    timing::write(line);
    timing::write("end\n");
    return 0;
}
