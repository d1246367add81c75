// Kinematic blocks for one joint: PID (Eq. 5) and WSPD (Eq. 30b), and the gain ramp (Eq. 36).
#pragma once
#include <cmath>
#include <cstddef>

#include "weights.hpp"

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
// weighted sum, History (float, the default) or FixedHistory (fixed_history.hpp).
template <typename T, typename Hist = History<T, 2>>
struct WSPDBlock {
    Hist hist;
    void reset() { hist.reset(); }
    T step(const Gains<T>& g, const T (&c)[kMaxHistory], T e, T ed, T qdd_nom, T dt) {
        const T x[2] = {e, ed};
        hist.push(x);
        T sums[2];
        hist.weighted_sum(c, sums);
        const T L = g.Lambda, lam = g.lam;
        const T e_term = e - L * dt * sums[0];
        const T ed_term = ed - L * dt * sums[1];
        return qdd_nom + (lam + L) * ed_term + L * lam * e_term;
    }
};

}  // namespace fpic
