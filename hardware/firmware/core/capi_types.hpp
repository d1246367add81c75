// The controller structs of the host C ABIs (core/capi.cpp: fpic_*, timing/variant_capi.cpp:
// fpicx_*) and their conversion to and from the core's types. Scalars cross the ABI as double
// (hardware/firmware/bindings.py: Params, Output); the core runs in T. No heap.
#pragma once

#include "controller.hpp"

extern "C" {

struct fpic_params {
    int block;
    int deformation;
    int H;
    int reserved;
#define FPIC_ABI_MEMBER(name) double name;
    FPIC_FIRMWARE_REALS(FPIC_ABI_MEMBER)  // registry order (bindings.Params)
#undef FPIC_ABI_MEMBER
};

struct fpic_output {
    double pwm, qdd_des, qdd_def, angle;
    double q_meas, qd_meas, qdd_meas, e_meas;
    int status;
    int reserved;
};

}  // extern "C"

namespace fpic {
namespace capi {

// The kernel of fpic_create_kernel: kind (KernelKind), n terms; soe: a = rates, b = weights;
// taps: a = taps (rounded to f32, as on the wire). False when n is too large.
inline bool make_kernel(int kind, int n, const double* a, const double* b, Kernel& k) {
    k.kind = std::uint8_t(kind);
    k.n = std::uint16_t(n);
    if (n < 0 || (kind == kKernelSoe && std::size_t(n) > kMaxSoe) ||
        (kind == kKernelTaps && std::size_t(n) > kMaxTaps))
        return false;
    for (int i = 0; i < n; ++i) {
        if (kind == kKernelSoe) {
            k.rate[i] = a[i];
            k.weight[i] = b[i];
        } else if (kind == kKernelTaps) {
            k.taps[i] = float(a[i]);
        }
    }
    return true;
}

template <typename T>
ControllerParams<T> convert(const fpic_params& p) {
    ControllerParams<T> q{};
    q.block = p.block;
    q.deformation = p.deformation;
    q.H = p.H;
#define FPIC_CONVERT_REAL(name) q.name = T(p.name);
    FPIC_FIRMWARE_REALS(FPIC_CONVERT_REAL)
#undef FPIC_CONVERT_REAL
    return q;
}

template <typename T>
void copy_out(const ControllerOutput<T>& o, fpic_output* out) {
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

}  // namespace capi
}  // namespace fpic
