// The rig's open-loop excitation (identification experiments chirp, prbs, steps, ramp,
// reversals): the samples of hardware/excitation.py, in double and in the same order of
// operations (a test compiles this header and compares them):
//   chirp: u_i = A·sin(2π·(f0·t + (f1 − f0)·t²/(2·T))), t = i·δt, T = N·δt;
//   prbs:  ±A from a 16-bit Galois LFSR (taps 0xB400, seed 0xACE1), one bit every
//          max(1, ⌊0.44/(f1·δt) + ½⌋) steps (flat to −3 dB up to ≈ f1);
//   steps: +A, 0, −A, 0, … each held 1/(4·f0) s;
//   ramp:  A·(4p | 2 − 4p | 4p − 4) on p = x − ⌊x⌋ ∈ [0, ¼) | [¼, ¾) | [¾, 1), x = f0·t (a
//          triangle 0 → A → −A → 0 of period 1/f0: deadband and breakaway);
//   reversals: +A, −A, … each held 1/(2·f0) s (backlash).
// No heap, no state but the step, the LFSR and the current level.
#pragma once
#include <cmath>
#include <cstdint>

namespace fpic {

enum ExcitationKind : std::uint8_t { kChirp = 0, kPrbs = 1, kSteps = 2, kRamp = 3, kReversals = 4 };

constexpr std::uint16_t kPrbsSeed = 0xACE1;
constexpr std::uint16_t kPrbsTaps = 0xB400;

inline std::uint32_t prbs_bit_steps(double f1, double dt) {
    const double x = std::floor(0.44 / (f1 * dt) + 0.5);
    return x < 1.0 ? 1u : std::uint32_t(x);
}

struct Excitation {
    std::uint8_t kind = kChirp;
    double A = 0, f0 = 1, f1 = 1, dt = 0.004;
    std::uint32_t n_steps = 1, bit = 1, i = 0;
    std::uint16_t lfsr = kPrbsSeed;
    double level = 0;

    void configure(std::uint8_t k, double amplitude, double f_lo, double f_hi, double period,
                   std::uint32_t steps) {
        kind = k;
        A = amplitude;
        f0 = f_lo;
        f1 = f_hi;
        dt = period;
        n_steps = steps;
        bit = prbs_bit_steps(f1, dt);
        i = 0;
        lfsr = kPrbsSeed;
        level = 0;
    }

    // The next sample [PWM] (advances one control step).
    double next() {
        double u;
        if (kind == kChirp) {
            const double t = double(i) * dt;
            const double T = double(n_steps) * dt;
            const double phase =
                2.0 * 3.14159265358979323846 * (f0 * t + (f1 - f0) * t * t / (2.0 * T));
            u = A * std::sin(phase);
        } else if (kind == kPrbs) {
            if (i % bit == 0) {
                const unsigned lsb = lfsr & 1u;
                lfsr = std::uint16_t(lfsr >> 1);
                if (lsb) lfsr = std::uint16_t(lfsr ^ kPrbsTaps);
                level = lsb ? A : -A;
            }
            u = level;
        } else if (kind == kSteps) {
            const long k = long(std::floor(double(i) * dt * 4.0 * f0)) % 4;
            u = k == 0 ? A : k == 2 ? -A : 0.0;
        } else if (kind == kRamp) {
            const double x = double(i) * dt * f0;
            const double p = x - std::floor(x);
            u = A * (p < 0.25 ? 4.0 * p : p < 0.75 ? 2.0 - 4.0 * p : 4.0 * p - 4.0);
        } else {
            const long k = long(std::floor(double(i) * dt * 2.0 * f0)) % 2;
            u = k == 0 ? A : -A;
        }
        ++i;
        return u;
    }
};

}  // namespace fpic
