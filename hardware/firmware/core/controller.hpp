// One control step of the rig, in fpic_jax's order: measure → kinematic block → deformation →
// output (Identity model: PWM = q̈Def). One joint, no heap, scalar type T (double on the host
// for the cross-check, float on the DUE).
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "encoder_sensing.hpp"
#include "fixed_history.hpp"
#include "kernel.hpp"
#include "kinematic.hpp"
#include "params_generated.hpp"
#include "rotation.hpp"
#include "weights.hpp"

namespace fpic {

enum Block : int { kBlockPID = 0, kBlockWSPD = 1 };
enum DeformationKind : int { kDeformNone = 0, kDeformRotation = 1 };

// Status bits, as fpic_jax.Status.
enum StatusBits : int { kNonfinite = 1, kDiverged = 2, kRExceeded = 4, kSaturated = 8 };

// The law's parameters: the structure, then the reals of fpic_jax.PARAMS's firmware entries in
// registry order (FPIC_FIRMWARE_REALS: dt [s], Lambda, ..., f_c and resolution of the encoder
// sensing — resolution <= 0: position is used as given —, pwm_limit: |PWM| above which SATURATED
// is set, 255 on the rig).
template <typename T>
struct ControllerParams {
    int block;        // Block
    int deformation;  // DeformationKind
    int H;            // memory length [steps]
#define FPIC_PARAM_MEMBER(name) T name;
    FPIC_FIRMWARE_REALS(FPIC_PARAM_MEMBER)
#undef FPIC_PARAM_MEMBER
};

template <typename T>
struct ControllerOutput {
    T pwm, qdd_des, qdd_def, angle;
    T q_meas, qd_meas, qdd_meas, e_meas;
    int status;
};

// Hist: the WSPD history type — History<T, 2> (float weighted sum, the default) or
// FixedHistory<T, 2> (integer weighted sum, FixedSumController below).
template <typename T, typename Hist = History<T, 2>>
struct Controller {
    ControllerParams<T> prm;
    T c[kMaxHistory];
    EncoderSensing<T> sensing;
    PIDBlock<T> pid;
    WSPDBlock<T, Hist> wspd;
    RotationDeformation<T> rot;
    std::size_t i;

    // Returns false on invalid parameters (controller left unusable). kernel: the WSPD sum's
    // kernel (kernel.hpp; nullptr or kKernelPaper: the forgetting weights of p, ε, H; taps:
    // M ≤ H free taps, normalised here; soe: K terms over the window H).
    bool configure(const ControllerParams<T>& p, const Kernel* kernel = nullptr) {
        prm = p;
        if (!(p.dt > T(0)) || p.H < 1 || p.H > int(kMaxHistory)) return false;
        if (p.block != kBlockPID && p.block != kBlockWSPD) return false;
        if (p.deformation != kDeformNone && p.deformation != kDeformRotation) return false;
        if (!(p.f_c > T(0)) || !(p.f_c * p.dt < T(0.5))) return false;
        const std::uint8_t kind = kernel ? kernel->kind : std::uint8_t(kKernelPaper);
        wspd.use_soe = kind == kKernelSoe;
        wspd.H = std::size_t(p.H);
        if (kind == kKernelPaper) {
            if (!forgetting_weights(p.p, p.eps, std::size_t(p.H), c)) return false;
        } else if (kind == kKernelTaps) {
            if (kernel->n > p.H || !normalised_taps(kernel->taps, kernel->n, c)) return false;
        } else if (kind == kKernelSoe) {
            if (!wspd.soe.configure(kernel->rate, kernel->weight, kernel->n, std::size_t(p.H)))
                return false;
            for (std::size_t l = 0; l < kMaxHistory; ++l) c[l] = T(l == 0);  // (not read)
        } else {
            return false;
        }
        wspd.hist.set_weights(c);
        sensing.configure(p.f_c, p.dt, p.resolution);
        reset();
        return true;
    }

    void reset() {
        sensing.reset();
        pid.reset();
        wspd.reset();
        rot.reset();
        i = 0;
    }

    // position: encoder reading [rad]; q_nom, qd_nom, qdd_nom: the nominal trajectory at t_i.
    // first restarts the histories (step index 0).
    ControllerOutput<T> step(T position, T q_nom, T qd_nom, T qdd_nom, bool first) {
        if (first) reset();
        return step_measured(sensing.measure(position, first, prm.dt), q_nom, qd_nom, qdd_nom,
                             first);
    }

    // The same step from an integer encoder count (the board's input).
    ControllerOutput<T> step_count(std::int32_t count, T q_nom, T qd_nom, T qdd_nom,
                                   bool first) {
        if (first) reset();
        return step_measured(sensing.measure_count(count, first, prm.dt), q_nom, qd_nom, qdd_nom,
                             first);
    }

    ControllerOutput<T> step_measured(const Measurement<T>& m, T q_nom, T qd_nom, T qdd_nom,
                                      bool first) {
        ControllerOutput<T> out{};
        const T e = q_nom - m.q;
        const T ed = qd_nom - m.qd;
        const Gains<T> g = ramp_gains(prm.Lambda, prm.lam, prm.ramp_steps, i);
        const T qdd_des = prm.block == kBlockPID ? pid.step(g, e, ed, qdd_nom, prm.dt)
                                                 : wspd.step(g, c, e, ed, qdd_nom, prm.dt);
        T qdd_def = qdd_des, angle = T(0);
        int status = 0;
        if (prm.deformation == kDeformRotation) {
            const RotationResult<T> r =
                rot.step(qdd_des, m.qdd_prev, first, prm.R, prm.lambda_a, prm.eps_rot, prm.qdd_max);
            qdd_def = rot.qdd_def;
            angle = r.angle;
            if (r.exceeded) status |= kRExceeded;
        }
        out.pwm = qdd_def;
        out.qdd_des = qdd_des;
        out.qdd_def = qdd_def;
        out.angle = angle;
        out.q_meas = m.q;
        out.qd_meas = m.qd;
        out.qdd_meas = m.qdd_prev;
        out.e_meas = e;
        const bool finite = std::isfinite(out.pwm) && std::isfinite(qdd_des) &&
                            std::isfinite(angle) && std::isfinite(m.qd) &&
                            std::isfinite(m.qdd_prev);
        if (!finite) status |= kNonfinite;
        // FixedHistory only: |e| or |ė| beyond its range (2048 rad, rad/s) was clipped.
        if (prm.block == kBlockWSPD && wspd.hist.clipped()) status |= kDiverged;
        if (std::fabs(out.pwm) > prm.pwm_limit) status |= kSaturated;
        out.status = status;
        ++i;
        return out;
    }
};

// The fast variant for a core without an FPU: the same controller, the WSPD weighted sum in
// fixed point (fixed_history.hpp); measured on a Cortex-M3: hardware/firmware/timing/.
template <typename T>
using FixedSumController = Controller<T, FixedHistory<T, 2>>;

}  // namespace fpic
