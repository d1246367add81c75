// The weighted sum's kernel (issue 12): the paper's forgetting weights over an exact window
// (weights.hpp, the reference), a sum of exponentials ("soe", exactly windowed) or free taps,
// and the board's cost model that refuses a kernel which would miss the control cycle.
//
// soe: kernel data (H, r_k ∈ (0, 1], w_k), k < K. C_l = Σ_k w_k r_k^l / Z for l < H,
// Z = Σ_k w_k G_k, G_k = Σ_{l<H} r_k^l (= H for r_k = 1). State s_k = Σ_{l<H} r_k^l x_{t−l},
// updated s_k ← r_k s_k + x_t − r_k^H x_{t−H}; output Σ_k w_k s_k / Z. The past before the first
// sample is that first sample (s_k starts at x_0·G_k; x_{t−H} = x_0 while t < H), as the ring.
// x_{t−H} comes from the history's ring (its delay line: History/FixedHistory::delayed), so the
// sample added and the one dropped H steps later are the same bits. The state is double
// (SoeSum<W, double>: the board's choice, docs/choices.md "The board's kernels"): a float state
// is 3.6x less accurate for 18 % less work a term (tests/test_firmware_kernels.py). No heap.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "weights.hpp"

namespace fpic {

enum KernelKind : std::uint8_t { kKernelPaper = 0, kKernelSoe = 1, kKernelTaps = 2 };
constexpr std::size_t kMaxSoe = 64;             // K ≤ kMaxSoe (fpic_jax.Soe defaults to 56)
constexpr std::size_t kMaxTaps = kMaxHistory;   // M ≤ H ≤ kMaxHistory

// A kernel as the host describes it (the wire's values: f64 rates and weights, f32 taps).
// (The accessors r, w, tap are shared with storage.hpp's KernelView, a kernel read in place.)
struct Kernel {
    std::uint8_t kind = kKernelPaper;
    std::uint16_t n = 0;  // K (soe), M (taps), 0 (paper: p, ε, H of the table)
    double rate[kMaxSoe];
    double weight[kMaxSoe];
    float taps[kMaxTaps];

    double r(std::size_t i) const { return rate[i]; }
    double w(std::size_t i) const { return weight[i]; }
    float tap(std::size_t i) const { return taps[i]; }
};

// K exactly windowed sums of exponentials of W signals; state in S.
template <std::size_t W, typename S = double>
struct SoeSum {
    std::size_t K = 0;
    S r[kMaxSoe], rH[kMaxSoe], g[kMaxSoe], a[kMaxSoe];  // r, r^H, G = Σ_{l<H} r^l, w / Z
    S s[kMaxSoe][W];

    // False (and K = 0) unless 1 ≤ K ≤ kMaxSoe, 1 ≤ H ≤ kMaxHistory, every rate in (0, 1],
    // every weight finite and Z > 0 finite.
    bool configure(const double* rate, const double* weight, std::size_t k, std::size_t H) {
        K = 0;
        if (k < 1 || k > kMaxSoe || H < 1 || H > kMaxHistory) return false;
        double G[kMaxSoe], Z = 0.0;
        for (std::size_t i = 0; i < k; ++i) {
            const double wi = weight[i];
            if (!(rate[i] > 0.0 && rate[i] <= 1.0) || !(wi - wi == 0.0)) return false;
            // the rate the state runs on (rounded to S first): r^H, G and Z are that rate's
            const double ri = double(S(rate[i])) > 0.0 ? double(S(rate[i])) : rate[i];
            const double d = ri - 1.0;  // exact (Sterbenz) for r ∈ [1/2, 1]
            const double lr = std::log1p(d) * double(H);
            G[i] = ri == 1.0 ? double(H) : std::expm1(lr) / d;
            r[i] = S(ri);
            rH[i] = S(ri == 1.0 ? 1.0 : std::exp(lr));
            g[i] = S(G[i]);
            Z += wi * G[i];
        }
        if (!(Z > 0.0) || !(Z - Z == 0.0)) return false;
        for (std::size_t i = 0; i < k; ++i) a[i] = S(weight[i] / Z);
        K = k;
        return true;
    }

    // The window's weighted sum after sample x (t = 0: first; old = x_{t−H} as held).
    void update(const double (&x)[W], const double (&old)[W], bool first, S (&out)[W]) {
        for (std::size_t j = 0; j < W; ++j) out[j] = S(0);
        if (first) {
            for (std::size_t k = 0; k < K; ++k)
                for (std::size_t j = 0; j < W; ++j) s[k][j] = S(x[j]) * g[k];
        } else {
            for (std::size_t k = 0; k < K; ++k)
                for (std::size_t j = 0; j < W; ++j)
                    s[k][j] = r[k] * s[k][j] + S(x[j]) - rH[k] * S(old[j]);
        }
        for (std::size_t k = 0; k < K; ++k)
            for (std::size_t j = 0; j < W; ++j) out[j] += a[k] * s[k][j];
    }
};

// ---- the board's cost model (bench/bench_firmware_timing.py: App<float, ...,
// FixedSumController<float>>::tick, -Os, on the Cortex-M3 under qemu -icount; measured 21 570
// instructions at H = 350; the controller's step: exact 14 298 + 10.2 per weight, soe
// ≈ 11 600 + 707 per term, whatever H): instructions of one WSPD tick = kTickBase +
// kTickPerTap × (weights summed: H for the paper kernel, M for taps) or kTickBase +
// kTickPerTerm × K (soe), each rounded up from the measurement. A WSPD set is refused when
// kCyclesPerInstruction × that exceeds kTickBudget × dt × kCpuHz: the tick must leave 40 % of
// the period to the link and the rest of the loop (at δt = 4 ms: H ≤ 2000 and K ≤ 64 fit; at
// 1 ms: H ≤ 563 or K ≤ 8).
constexpr double kTickBase = 19000.0;
constexpr double kTickPerTap = 11.0;
constexpr double kTickPerTerm = 720.0;
constexpr double kCyclesPerInstruction = 2.0;  // pessimistic (the bench's CPI range 1–2)
constexpr double kCpuHz = 84e6;                // the DUE's SAM3X8E
constexpr double kTickBudget = 0.6;            // of the control period

// Instructions of one WSPD tick with this kernel (kind, n: K or M; H: the memory length).
inline double tick_instructions(std::uint8_t kind, std::size_t n, std::size_t H) {
    if (kind == kKernelSoe) return kTickBase + kTickPerTerm * double(n);
    return kTickBase + kTickPerTap * double(kind == kKernelTaps ? n : H);
}

// Seconds of one tick at kCpuHz and kCyclesPerInstruction.
inline double tick_seconds(std::uint8_t kind, std::size_t n, std::size_t H) {
    return tick_instructions(kind, n, H) * kCyclesPerInstruction / kCpuHz;
}

}  // namespace fpic
