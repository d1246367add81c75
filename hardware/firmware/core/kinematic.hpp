// Kinematic blocks for one joint: PID (Eq. 5) and WSPD (Eq. 30b), and the gain ramp (Eq. 36).
#pragma once
#include <cmath>
#include <cstddef>

#include "kernel.hpp"
#include "weights.hpp"

// The soe kernel's state type (kernel.hpp): double, the board's choice; -DFPIC_SOE_STATE=float
// builds the float-state variant that tests/test_firmware_kernels.py measures against it.
#ifndef FPIC_SOE_STATE
#define FPIC_SOE_STATE double
#endif

namespace fpic {

template <typename T>
struct Gains {
    T Lambda;
    T lam;
};

// Eq. 36: g = g^N tanh(S / S^max), S = step + 1; ramp_steps <= 0 switches it off.
template <typename T>
Gains<T> ramp_gains(T Lambda, T lam, T ramp_steps, std::size_t step) {
    if (!(ramp_steps > T(0))) return {Lambda, lam};
    const T f = std::tanh(T(step + 1) / ramp_steps);
    return {Lambda * f, lam * f};
}

// q̈Des = q̈N + Λ³ e_int + 3Λ² e + 3Λ ė, e_int = δt Σ_{k<i} e_k (left rectangle).
template <typename T>
struct PIDBlock {
    T e_int;
    void reset() { e_int = T(0); }
    T step(const Gains<T>& g, T e, T ed, T qdd_nom, T dt) {
        const T L = g.Lambda;
        const T qdd = qdd_nom + L * L * L * e_int + T(3) * L * L * e + T(3) * L * ed;
        e_int += dt * e;
        return qdd;
    }
};

// q̈Des = q̈N + (λ+Λ)[ė − Λδt ΣC ė] + Λλ[e − Λδt ΣC e]. Hist: the history of (e, ė) and its
// weighted sum, History (float, the default) or FixedHistory (fixed_history.hpp). With
// use_soe the sums are the soe kernel's (kernel.hpp), over the same ring as its delay line.
template <typename T, typename Hist = History<T, 2>>
struct WSPDBlock {
    Hist hist;
    SoeSum<2, FPIC_SOE_STATE> soe;
    bool use_soe = false;
    std::size_t H = 1;  // the soe window [steps]
    void reset() { hist.reset(); }
    T step(const Gains<T>& g, const T (&c)[kMaxHistory], T e, T ed, T qdd_nom, T dt) {
        const T x[2] = {e, ed};
        T sums[2];
        if (use_soe) {
            const bool first = hist.count == 0;
            const double old[2] = {hist.delayed(H, 0), hist.delayed(H, 1)};  // before the push
            const double held[2] = {hist.held(e), hist.held(ed)};
            hist.push(x);
            FPIC_SOE_STATE s[2];
            soe.update(held, old, first, s);
            sums[0] = T(s[0]);
            sums[1] = T(s[1]);
        } else {
            hist.push(x);
            hist.weighted_sum(c, sums);
        }
        const T L = g.Lambda, lam = g.lam;
        const T e_term = e - L * dt * sums[0];
        const T ed_term = ed - L * dt * sums[1];
        return qdd_nom + (lam + L) * ed_term + L * lam * e_term;
    }
};

}  // namespace fpic
