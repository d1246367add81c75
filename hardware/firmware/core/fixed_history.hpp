// The fast weighted sum for a core without an FPU (the DUE's Cortex-M3): the history of
// History<T, W> (weights.hpp) kept in fixed point, summed in integers (int32 × int32 → int64
// accumulate, one SMLAL per product) instead of soft float. Same interface as History, so
// Controller<T, FixedHistory<T, 2>> (FixedSumController, controller.hpp) is the fast variant.
//
// Samples: Q11.20 int32 (|x| < 2048 in the signal's unit — rad, rad/s —, step 2^-20 ≈ 9.5e-7),
// rounded to nearest; a sample outside that range (or NaN) is clipped (NaN: 0) and clipped()
// stays true until reset(). Weights: Q1.30, rounded, and the largest corrected so that they sum
// to exactly 2^30 (the weights still sum to 1). Accumulator: |Σ c_l x_l| ≤ 2^30 · 2^31 = 2^61,
// so no int64 overflow for any input. Error of the sum: ≤ 2^-21 from the sample rounding plus
// ≈ 350 · 2^-31 · max|x| from the weight rounding — far below float32's 2^-24 relative on
// signals of order 1 (the measured loop-level error: tests/test_firmware_timing.py).
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "weights.hpp"

namespace fpic {

template <typename T, std::size_t W>
struct FixedHistory {
    static constexpr int kSampleFracBits = 20;
    static constexpr int kWeightFracBits = 30;

    std::int32_t cq[kMaxHistory];  // Q1.30 weights, 0 from n_weights on
    std::size_t n_weights;         // weights beyond this index are 0
    std::int32_t buf[kMaxHistory][W];
    std::int32_t first[W];
    std::size_t count;  // samples pushed so far
    bool clip;          // a sample was clipped since reset

    // Convert the float weights once (at configure): rounded, the largest corrected so that
    // the Q1.30 weights sum to exactly 2^30.
    void set_weights(const T (&c)[kMaxHistory]) {
        const T scale = T(std::int32_t(1) << kWeightFracBits);
        std::int64_t sum = 0;
        std::size_t largest = 0;
        n_weights = 0;
        for (std::size_t l = 0; l < kMaxHistory; ++l) {
            const T v = c[l] * scale;
            cq[l] = v > T(0) ? std::int32_t(v + T(0.5)) : 0;
            sum += cq[l];
            if (cq[l] > cq[largest]) largest = l;
            if (cq[l] != 0) n_weights = l + 1;
        }
        cq[largest] += std::int32_t((std::int64_t(1) << kWeightFracBits) - sum);
        if (n_weights == 0) n_weights = 1;
    }

    void reset() {
        count = 0;
        clip = false;
    }
    bool clipped() const { return clip; }

    // x_{count−d}[j] as held (dequantised; History::delayed): the soe kernel's delay line.
    double delayed(std::size_t d, std::size_t j) const {
        if (count == 0) return 0.0;
        const std::int32_t q = d > count ? first[j] : buf[(count - d) % kMaxHistory][j];
        return double(q) * (1.0 / double(std::int32_t(1) << kSampleFracBits));  // exact
    }
    // A sample as this history will hold it (the soe kernel adds exactly what it later drops).
    double held(T x) {
        const std::int32_t q = to_fixed(x);
        return double(q) * (1.0 / double(std::int32_t(1) << kSampleFracBits));
    }

    std::int32_t to_fixed(T x) {
        const T hi = T(2147483520.0);  // 2^31 − 2^7: below 2^31 in float and double
        T s = x * T(std::int32_t(1) << kSampleFracBits);
        if (!(s == s)) {
            clip = true;
            return 0;
        }
        if (s > hi || s < -hi) {
            clip = true;
            s = s > T(0) ? hi : -hi;
        }
        return std::int32_t(s + (s >= T(0) ? T(0.5) : T(-0.5)));
    }

    void push(const T (&x)[W]) {
        std::int32_t q[W];
        for (std::size_t j = 0; j < W; ++j) q[j] = to_fixed(x[j]);
        if (count == 0)
            for (std::size_t j = 0; j < W; ++j) first[j] = q[j];
        const std::size_t k = count % kMaxHistory;
        for (std::size_t j = 0; j < W; ++j) buf[k][j] = q[j];
        ++count;
    }

    // Weighted sum of the newest sample and its past (the float weights c are not read: the
    // Q1.30 copy from set_weights is). Two contiguous runs of the ring, no per-element modulo.
    void weighted_sum(const T (&c)[kMaxHistory], T (&out)[W]) const {
        (void)c;
        for (std::size_t j = 0; j < W; ++j) out[j] = T(0);
        if (count == 0) return;
        const std::size_t k = (count - 1) % kMaxHistory;
        const std::size_t stored = count < kMaxHistory ? count : kMaxHistory;
        const std::size_t m = stored < n_weights ? stored : n_weights;
        std::int64_t acc[W] = {};
        std::int64_t tail = 0;  // weight of the past before the first sample
        for (std::size_t l = m; l < n_weights; ++l) tail += cq[l];
        for (std::size_t j = 0; j < W; ++j) acc[j] = tail * first[j];
        const std::size_t n1 = m < k + 1 ? m : k + 1;  // slots k, k−1, …, k−n1+1
        for (std::size_t l = 0; l < n1; ++l)
            for (std::size_t j = 0; j < W; ++j) acc[j] += std::int64_t(cq[l]) * buf[k - l][j];
        for (std::size_t l = n1; l < m; ++l)  // the ring wrapped: slots kMaxHistory−1, …
            for (std::size_t j = 0; j < W; ++j)
                acc[j] += std::int64_t(cq[l]) * buf[k + kMaxHistory - l][j];
        const T unit = T(1) / T(std::int64_t(1) << (kSampleFracBits + kWeightFracBits));
        for (std::size_t j = 0; j < W; ++j) out[j] = T(acc[j]) * unit;
    }
};

}  // namespace fpic
