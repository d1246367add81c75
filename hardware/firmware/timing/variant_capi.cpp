// C ABI of the fast variant (FixedSumController, core/fixed_history.hpp) for the host build, so
// that pytest drives it against fpic_jax exactly as core/capi.cpp drives the default
// controller: the same parameter and output structs, the same step and step_count entries
// (prefix fpicx_). The core runs in FPIC_SCALAR (double by default, float for the DUE's type).
#include <cstddef>
#include <cstdint>

#include "../core/controller.hpp"

#ifndef FPIC_SCALAR
#define FPIC_SCALAR double
#endif

using Scalar = FPIC_SCALAR;

extern "C" {

// Layout as fpic_params / fpic_output of core/capi.cpp.
struct fpicx_params {
    int block;
    int deformation;
    int H;
    int reserved;
    double dt, Lambda, lam, p, eps;
    double lambda_a, R, qdd_max, eps_rot, ramp_steps;
    double f_c, resolution, pwm_limit;
};

struct fpicx_output {
    double pwm, qdd_des, qdd_def, angle;
    double q_meas, qd_meas, qdd_meas, e_meas;
    int status;
    int reserved;
};

}  // extern "C"

namespace {
constexpr int kPool = 4;
fpic::FixedSumController<Scalar> g_pool[kPool];
bool g_used[kPool];

void copy_out(const fpic::ControllerOutput<Scalar>& o, fpicx_output* out) {
    out->pwm = double(o.pwm);
    out->qdd_des = double(o.qdd_des);
    out->qdd_def = double(o.qdd_def);
    out->angle = double(o.angle);
    out->q_meas = double(o.q_meas);
    out->qd_meas = double(o.qd_meas);
    out->qdd_meas = double(o.qdd_meas);
    out->e_meas = double(o.e_meas);
    out->status = o.status;
    out->reserved = 0;
}

bool valid(int h) { return h >= 0 && h < kPool && g_used[h]; }
}  // namespace

extern "C" {

int fpicx_scalar_size(void) { return int(sizeof(Scalar)); }

// A controller handle ≥ 0, −1 when the pool (4) is full, −2 on invalid parameters.
int fpicx_create(const fpicx_params* p) {
    for (int h = 0; h < kPool; ++h) {
        if (g_used[h]) continue;
        fpic::ControllerParams<Scalar> q{};
        q.block = p->block;
        q.deformation = p->deformation;
        q.H = p->H;
        q.dt = Scalar(p->dt);
        q.Lambda = Scalar(p->Lambda);
        q.lam = Scalar(p->lam);
        q.p = Scalar(p->p);
        q.eps = Scalar(p->eps);
        q.lambda_a = Scalar(p->lambda_a);
        q.R = Scalar(p->R);
        q.qdd_max = Scalar(p->qdd_max);
        q.eps_rot = Scalar(p->eps_rot);
        q.ramp_steps = Scalar(p->ramp_steps);
        q.f_c = Scalar(p->f_c);
        q.resolution = Scalar(p->resolution);
        q.pwm_limit = Scalar(p->pwm_limit);
        if (!g_pool[h].configure(q)) return -2;
        g_used[h] = true;
        return h;
    }
    return -1;
}

void fpicx_destroy(int h) {
    if (h >= 0 && h < kPool) g_used[h] = false;
}

// 0 on success, −1 for an invalid handle.
int fpicx_step(int h, double position, double q_nom, double qd_nom, double qdd_nom, int first,
               fpicx_output* out) {
    if (!valid(h)) return -1;
    copy_out(g_pool[h].step(Scalar(position), Scalar(q_nom), Scalar(qd_nom), Scalar(qdd_nom),
                            first != 0),
             out);
    return 0;
}

int fpicx_step_count(int h, std::int32_t count, double q_nom, double qd_nom, double qdd_nom,
                     int first, fpicx_output* out) {
    if (!valid(h)) return -1;
    copy_out(g_pool[h].step_count(count, Scalar(q_nom), Scalar(qd_nom), Scalar(qdd_nom),
                                  first != 0),
             out);
    return 0;
}

}  // extern "C"
