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
#include <new>

#include "../core/controller.hpp"
#include "platform.hpp"
#include "print.hpp"
#include "scenario.hpp"

namespace {

constexpr int kSteps = 400;
constexpr int kSteady = 350;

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
    const bool wspd = block == fpic::kBlockWSPD;
    timing::Line line;
    line.s("run ").s(variant).s(" ").s(scalar).s(wspd ? " wspd " : " pid ").i(H).s(" ");
    line.hex(wspd ? 0.004 : 0.0015).s("\n").flush();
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
        line.s("o ").i(i).s(" ").hex(double(o.pwm)).s(" ").hex(double(o.qdd_des)).s(" ");
        line.hex(double(o.angle)).s(" ").i(o.status).s(" ").u(ticks).s("\n").flush();
    }
    line.s("t ").u(total).s(" ").u(steady).s(" ").u(std::uint32_t(kSteps - kSteady)).s(" ");
    line.u(worst).s("\n").flush();
}

}  // namespace

namespace {
// One controller at a time in one static pool (four 2000-slot controllers do not fit the
// DUE's 96 KB the linker script allows).
constexpr std::size_t kPoolSize = sizeof(fpic::Controller<double>) > sizeof(fpic::FixedSumController<double>)
                                      ? sizeof(fpic::Controller<double>)
                                      : sizeof(fpic::FixedSumController<double>);
alignas(8) unsigned char g_pool[kPoolSize];

template <typename Ctl, typename T>
void run_fresh(const char* variant, const char* scalar, int block, int H) {
    Ctl* ctl = new (g_pool) Ctl();
    run<Ctl, T>(*ctl, variant, scalar, block, H);
    ctl->~Ctl();
}

}  // namespace

int main() {
    timing::timer_start();
    const int configs[][2] = {
        {fpic::kBlockWSPD, 350}, {fpic::kBlockWSPD, 40}, {fpic::kBlockPID, 350}};
    for (const auto& c : configs) {
        run_fresh<fpic::Controller<float>, float>("reference", "float", c[0], c[1]);
        run_fresh<fpic::Controller<double>, double>("reference", "double", c[0], c[1]);
        run_fresh<fpic::FixedSumController<float>, float>("fixed", "float", c[0], c[1]);
        run_fresh<fpic::FixedSumController<double>, double>("fixed", "double", c[0], c[1]);
    }
    const std::uint32_t n = 1000000;
    timing::Line line;
    line.s("calib ").u(timing::calibrate(n)).s(" ").u(2 * n + 2).s("\n").flush();
    timing::write("end\n");
    return 0;
}
