// The deterministic input of the timing run: a nominal trajectory (smooth steps up and down,
// 1 rad, 1 s period) and an encoder count that follows it 10 ms late with ±1 count of jitter
// from an integer LCG. Computed in double with + − × / and floor only (correctly rounded in
// IEEE and in libgcc's soft float), so the host and the Cortex-M3 feed identical inputs.
#pragma once
#include <cmath>
#include <cstdint>

namespace timing {

constexpr double kResolution = 0.002997702913730719;  // 2π/2096 rad per count, as the rig

struct Nominal {
    double q, qd, qdd;
};

// Smooth step h(s) = 3s² − 2s³ up over the first half period, down over the second.
inline Nominal nominal(double t) {
    const double P = 1.0, Q = 1.0, half = P / 2;
    const double u = t / P - std::floor(t / P);
    const bool up = u < 0.5;
    const double s = up ? 2 * u : 2 - 2 * u;
    const double ds = up ? 1 / half : -1 / half;
    return {Q * (3 * s * s - 2 * s * s * s), Q * 6 * s * (1 - s) * ds, Q * (6 - 12 * s) * ds * ds};
}

struct Input {
    std::int32_t count;
    Nominal nom;
};

struct Scenario {
    double dt;
    std::uint32_t lcg;
    explicit Scenario(double dt_) : dt(dt_), lcg(12345u) {}
    Input at(int i) {
        lcg = lcg * 1664525u + 1013904223u;
        const int jitter = int(lcg >> 30) % 3 - 1;
        const double t = i * dt;
        const double lagged = t < 0.01 ? 0.0 : nominal(t - 0.01).q;
        return {std::int32_t(std::floor(lagged / kResolution + 0.5)) + jitter, nominal(t)};
    }
};

}  // namespace timing
