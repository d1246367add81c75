// Normalised forgetting weights (paper Eq. 34, SPEC §1) and the weighted sum over a history
// "filled with the first sample". Platform independent: no heap, no Arduino.h.
#pragma once
#include <cmath>
#include <cstddef>

namespace fpic {

constexpr std::size_t kMaxHistory = 350;  // H ≤ kMaxHistory (the rig's H = 350)

// C_l = w_l / sum_k w_k, w_l / w_0 = exp(-p (log(eps + l) - log eps)), l < H; 0 beyond.
// Returns false (weights untouched) if H is out of range or p, eps invalid.
template <typename T>
bool forgetting_weights(T p, T eps, std::size_t H, T (&c)[kMaxHistory]) {
    if (H < 1 || H > kMaxHistory || !(eps > T(0)) || !(p >= T(0))) return false;
    const T log_eps = std::log(eps);
    T sum = T(0);
    for (std::size_t l = 0; l < kMaxHistory; ++l) {
        c[l] = l < H ? std::exp(-p * (std::log(eps + T(l)) - log_eps)) : T(0);
        sum += c[l];
    }
    for (std::size_t l = 0; l < kMaxHistory; ++l) c[l] /= sum;
    return true;
}

// History of W signals; sample i lives in slot i mod kMaxHistory. The weighted sum
// sum_{l < kMaxHistory} c_l x_{i-l} with x_k = x_0 for k < 0.
template <typename T, std::size_t W>
struct History {
    T buf[kMaxHistory][W];
    T first[W];
    std::size_t count;  // samples pushed so far

    void reset() { count = 0; }
    // The hooks of a history type (FixedHistory, fixed_history.hpp, converts the weights here
    // and reports clipped samples); the float history reads c as given and never clips.
    void set_weights(const T (&)[kMaxHistory]) {}
    bool clipped() const { return false; }

    void push(const T (&x)[W]) {
        if (count == 0)
            for (std::size_t j = 0; j < W; ++j) first[j] = x[j];
        const std::size_t k = count % kMaxHistory;
        for (std::size_t j = 0; j < W; ++j) buf[k][j] = x[j];
        ++count;
    }

    // Weighted sum of the newest sample (index count - 1) and its past.
    void weighted_sum(const T (&c)[kMaxHistory], T (&out)[W]) const {
        for (std::size_t j = 0; j < W; ++j) out[j] = T(0);
        if (count == 0) return;
        const std::size_t i = count - 1;
        const std::size_t k = i % kMaxHistory;
        const std::size_t stored = count < kMaxHistory ? count : kMaxHistory;
        T tail = T(0);
        for (std::size_t l = stored; l < kMaxHistory; ++l) tail += c[l];
        for (std::size_t l = 0; l < stored; ++l) {
            const std::size_t slot = (k + kMaxHistory - l) % kMaxHistory;
            for (std::size_t j = 0; j < W; ++j) out[j] += c[l] * buf[slot][j];
        }
        for (std::size_t j = 0; j < W; ++j) out[j] += tail * first[j];
    }
};

}  // namespace fpic
