// C ABI of the fast variant (FixedSumController, core/fixed_history.hpp) for the host build, so
// that pytest drives it against fpic_jax exactly as core/capi.cpp drives the default
// controller: the same parameter and output structs (core/capi_types.hpp), the same step and
// step_count entries (prefix fpicx_). The core runs in FPIC_SCALAR (double by default, float
// for the DUE's type).
#include <cstddef>
#include <cstdint>

#include "../core/capi_types.hpp"
#include "../core/controller.hpp"

#ifndef FPIC_SCALAR
#define FPIC_SCALAR double
#endif

using Scalar = FPIC_SCALAR;

namespace {
constexpr int kPool = 4;
fpic::FixedSumController<Scalar> g_pool[kPool];
bool g_used[kPool];
fpic::Kernel g_kernel;  // fpicx_create_kernel's (namespace scope: no static guard)

using fpic::capi::convert;
using fpic::capi::copy_out;

bool valid(int h) { return h >= 0 && h < kPool && g_used[h]; }
}  // namespace

extern "C" {

int fpicx_scalar_size(void) { return int(sizeof(Scalar)); }

// A controller handle ≥ 0, −1 when the pool (4) is full, −2 on invalid parameters.
int fpicx_create(const fpic_params* p) {
    for (int h = 0; h < kPool; ++h) {
        if (g_used[h]) continue;
        if (!g_pool[h].configure(convert<Scalar>(*p))) return -2;
        g_used[h] = true;
        return h;
    }
    return -1;
}

// The same with a kernel (capi::make_kernel); −2 on invalid parameters or kernel.
int fpicx_create_kernel(const fpic_params* p, int kind, int n, const double* a, const double* b) {
    fpic::Kernel& k = g_kernel;
    if (!fpic::capi::make_kernel(kind, n, a, b, k)) return -2;
    for (int h = 0; h < kPool; ++h) {
        if (g_used[h]) continue;
        if (!g_pool[h].configure(convert<Scalar>(*p), &k)) return -2;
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
               fpic_output* out) {
    if (!valid(h)) return -1;
    copy_out(g_pool[h].step(Scalar(position), Scalar(q_nom), Scalar(qd_nom), Scalar(qdd_nom),
                            first != 0),
             out);
    return 0;
}

int fpicx_step_count(int h, std::int32_t count, double q_nom, double qd_nom, double qdd_nom,
                     int first, fpic_output* out) {
    if (!valid(h)) return -1;
    copy_out(g_pool[h].step_count(count, Scalar(q_nom), Scalar(qd_nom), Scalar(qdd_nom),
                                  first != 0),
             out);
    return 0;
}

}  // extern "C"
