// Normalised forgetting weights (paper Eq. 34, SPEC §1) and the weighted sum over a history
// "filled with the first sample". Platform independent: no heap, no Arduino.h.
#pragma once
#include <cmath>
#include <cstddef>

namespace fpic {

// H ≤ kMaxHistory. The ring holds kMaxHistory samples per signal (the delay line the soe
// kernel reads x_{t−H} from, kernel.hpp): 2000 × 2 × 4 B = 16 KB for one joint's (e, ė) on the DUE.
constexpr std::size_t kMaxHistory = 2000;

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
    for (std::size_t l = 0; l < H; ++l) c[l] /= sum;
    return true;
}

// Free taps (kernel.hpp's taps kernel): c_l = taps_l / Σ taps for l < M, 0 beyond. Returns false
// (weights untouched) unless 1 ≤ M ≤ kMaxHistory and every tap is finite and ≥ 0 with a sum > 0.
template <typename T, typename Tap>
bool normalised_taps(const Tap* taps, std::size_t M, T (&c)[kMaxHistory]) {
    if (M < 1 || M > kMaxHistory) return false;
    T sum = T(0);
    for (std::size_t l = 0; l < M; ++l) {
        const T v = T(taps[l]);
        if (!(v >= T(0)) || !(v - v == T(0))) return false;
        sum += v;
    }
    if (!(sum > T(0))) return false;
    for (std::size_t l = 0; l < kMaxHistory; ++l) c[l] = l < M ? T(taps[l]) / sum : T(0);
    return true;
}

// History of W signals; sample i lives in slot i mod kMaxHistory. The weighted sum
// sum_{l < kMaxHistory} c_l x_{i-l} with x_k = x_0 for k < 0.
template <typename T, std::size_t W>
struct History {
    T buf[kMaxHistory][W];
    T first[W];
    std::size_t count;      // samples pushed so far
    std::size_t n_weights = kMaxHistory;  // weights beyond this index are 0 (set_weights)

    void reset() { count = 0; }
    // The hooks of a history type (FixedHistory, fixed_history.hpp, converts the weights here
    // and reports clipped samples); the float history reads c as given and never clips.
    void set_weights(const T (&c)[kMaxHistory]) {
        n_weights = 1;
        for (std::size_t l = 0; l < kMaxHistory; ++l)
            if (c[l] != T(0)) n_weights = l + 1;
    }
    bool clipped() const { return false; }

    // x_{count−d}[j] as this history holds it (d ≤ kMaxHistory; before the first sample: the
    // first; nothing pushed yet: 0). With d = H and before the push of x_count, the sample the
    // soe kernel's window drops (kernel.hpp).
    double delayed(std::size_t d, std::size_t j) const {
        if (count == 0) return 0.0;
        if (d > count) return double(first[j]);
        return double(buf[(count - d) % kMaxHistory][j]);
    }
    double held(T x) { return double(x); }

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
        const std::size_t held = count < kMaxHistory ? count : kMaxHistory;
        const std::size_t stored = held < n_weights ? held : n_weights;
        T tail = T(0);
        for (std::size_t l = stored; l < n_weights; ++l) tail += c[l];
        for (std::size_t l = 0; l < stored; ++l) {
            const std::size_t slot = (k + kMaxHistory - l) % kMaxHistory;
            for (std::size_t j = 0; j < W; ++j) out[j] += c[l] * buf[slot][j];
        }
        for (std::size_t j = 0; j < W; ++j) out[j] += tail * first[j];
    }
};

}  // namespace fpic
