// The kernels' timing run (issue 12): the DUE's controller, FixedSumController<float> (float,
// integer ring), with the paper's exact kernel and with soe kernels of K terms, at H = 350 and
// 2000, over the deterministic scenario of scenario.hpp. Same output format as main.cpp ("run",
// "o", "t" lines; timing.parse): variant "exact" or "soe<K>", scalar "float", block "wspd".
// H + 100 steps per run; the steps from H on are the steady ones (the window full).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <new>

#include "../core/controller.hpp"
#include "platform.hpp"
#include "print.hpp"
#include "scenario.hpp"

namespace {

using Ctl = fpic::FixedSumController<float>;
alignas(8) unsigned char g_pool[sizeof(Ctl)];
fpic::Kernel g_kernel;

fpic::ControllerParams<float> params(int H) {
    fpic::ControllerParams<float> p{};
    p.block = fpic::kBlockWSPD;
    p.deformation = fpic::kDeformRotation;
    p.dt = 0.004f;
    p.Lambda = 25.0f;
    p.lam = 95.0f;
    p.p = 1.0f;
    p.eps = 0.1f;
    p.H = H;
    p.lambda_a = 1.0f;
    p.R = 1e6f;
    p.qdd_max = 255.0f;
    p.eps_rot = 1e-12f;
    p.ramp_steps = 0.0f;
    p.f_c = 15.0f;
    p.resolution = float(timing::kResolution);
    p.pwm_limit = 255.0f;
    return p;
}

// K rates on a geometric grid of decay rates from 0.1/H to 3 (r = 1 first), equal weights:
// the cost does not depend on the values.
void soe_kernel(int K, int H) {
    g_kernel.kind = fpic::kKernelSoe;
    g_kernel.n = std::uint16_t(K);
    for (int k = 0; k < K; ++k) {
        const double s = k == 0 ? 0.0 : (0.1 / H) * std::pow(30.0 * H, double(k - 1) / (K > 2 ? K - 2 : 1));
        g_kernel.rate[k] = std::exp(-s);
        g_kernel.weight[k] = 1.0 / K;
    }
}

void run(const char* variant, int H, const fpic::Kernel* kernel) {
    Ctl* ctl = new (g_pool) Ctl();
    timing::Line line;
    line.s("run ").s(variant).s(" float wspd ").i(H).s(" ").hex(0.004).s("\n").flush();
    if (!ctl->configure(params(H), kernel)) {
        timing::write("configure failed\n");
        timing::exit(2);
    }
    timing::Scenario sc(0.004);
    const int steps = H + 100;
    std::uint32_t total = 0, steady = 0, worst = 0;
    for (int i = 0; i < steps; ++i) {
        const timing::Input in = sc.at(i);
        const std::uint32_t t0 = timing::timer_now();
        const fpic::ControllerOutput<float> o = ctl->step_count(
            in.count, float(in.nom.q), float(in.nom.qd), float(in.nom.qdd), i == 0);
        const std::uint32_t ticks = timing::timer_now() - t0;
        total += ticks;
        if (i >= H) steady += ticks;
        if (ticks > worst) worst = ticks;
        line.s("o ").i(i).s(" ").hex(double(o.pwm)).s(" ").hex(double(o.qdd_des)).s(" ");
        line.hex(double(o.angle)).s(" ").i(o.status).s(" ").u(ticks).s("\n").flush();
    }
    line.s("t ").u(total).s(" ").u(steady).s(" ").u(std::uint32_t(steps - H)).s(" ");
    line.u(worst).s("\n").flush();
    ctl->~Ctl();
}

}  // namespace

int main() {
    timing::timer_start();
    const int Hs[] = {350, 2000};
    const int Ks[] = {8, 16, 32};
    for (int H : Hs) {
        run("exact", H, nullptr);
        for (int K : Ks) {
            soe_kernel(K, H);
            char name[8] = "soe";
            name[3] = char('0' + K / 10);
            name[4] = char('0' + K % 10);
            name[5] = 0;
            run(name, H, &g_kernel);
        }
    }
    const std::uint32_t n = 1000000;
    timing::Line line;
    line.s("calib ").u(timing::calibrate(n)).s(" ").u(2 * n + 2).s("\n").flush();
    timing::write("end\n");
    return 0;
}
