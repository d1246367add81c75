// The emulated motor inside the qemu rig image: a C++ port of hardware/rig_model.py MotorPlant
// (itself the plain-float mirror of fpic_jax's DCMotor and integrate), one joint, in double,
// the same expressions in the same order, the bench's effects of issue 24 included (deadband,
// Stribeck, supply sag, current limit; the two-mass plant when backlash > 0). Loads as
// fpic_jax.motor_params("none" | "1" | "2"): only the spring stiffness D_s differs (0, 1611,
// 822 N/m), the effects off; the test checks every constant against fpic_jax, and a host build
// of this header against fpic_jax with every effect on.
#pragma once
#include <cmath>

namespace qemu_rig {

struct MotorParams {
    double J, tau_s, omega0, b, tau_c, v_s, theta_w, D_s, l_e, l_t, l_r0, u_max;
    double deadband, tau_st, v_st, sag, i_lim, backlash, k_g, c_g, sharpness;
};

constexpr MotorParams motor_params(int load) {
    // J, tau_s, omega0, b, tau_c, v_s, theta_w, D_s, l_e, l_t, l_r0, u_max,
    // deadband, tau_st, v_st, sag, i_lim, backlash, k_g, c_g, sharpness
    return {0.02,  4.41, 8.69, 0.005, 0.03, 0.05,
            0.002, load == 1 ? 1611.0 : load == 2 ? 822.0 : 0.0,
            0.01,  0.05, 0.04, 255.0,
            0.0,   0.0,  0.5,  0.0,   0.0,  0.0,
            2000.0, 0.5, 20.0};
}

// fpic_jax.motor_scenario's plant step: substeps = max(1, round(dt / kPlantDt)).
constexpr double kPlantDt = 5e-4;

// Python's round() of a non-negative double: half to even.
inline long round_half_even(double x) {
    const double f = std::floor(x);
    const double d = x - f;
    long n = long(f);
    if (d > 0.5 || (d == 0.5 && (n & 1))) ++n;
    return n;
}

class MotorPlant {
public:
    explicit MotorPlant(const MotorParams& p)
        : P(p),
          inertia_(p.J + p.theta_w),
          spring_(p.D_s * p.l_e * p.l_t),
          l2_(p.l_e * p.l_e + p.l_t * p.l_t),
          two_lelt_(2.0 * p.l_e * p.l_t) {}

    // The control period dt [s]: substeps and the sub-step h.
    void configure(double dt) {
        long n = round_half_even(dt / kPlantDt);
        substeps_ = n < 1 ? 1 : int(n);
        h_ = dt / substeps_;
    }

    // The shaft at q [rad] with speed qd (the bench homes it at rest before an experiment),
    // the backlash plant's motor side centred in its play.
    void home(double q, double qd = 0.0) {
        q_ = q;
        qd_ = qd;
        q_m_ = q;
        qd_m_ = qd;
    }

    // fpic_jax._effects: sqrt((x + d)^2 + eps^2), sqrt((x - d)^2 + eps^2), eps = d / sharpness
    // (1 at d = 0), and the smooth clip(x, -d, d) = (a - b) / 2.
    void hyperbolas(double x, double d, double& a, double& b) const {
        const double eps = d > 0.0 ? d / P.sharpness : 1.0;
        const double e2 = eps * eps;
        a = std::sqrt((x + d) * (x + d) + e2);
        b = std::sqrt((x - d) * (x - d) + e2);
    }
    double soft_clip(double x, double d) const {
        double a, b;
        hyperbolas(x, d, a, b);
        return 0.5 * (a - b);
    }

    double spring_torque(double q) const {
        const double L = std::sqrt(l2_ - two_lelt_ * std::cos(q));
        return spring_ * std::sin(q) * (1.0 - P.l_r0 / L);
    }

    // fpic_jax.drive_current: the armature current / stall current (deadband, sag, limit).
    double current(double u, double qd) const {
        const double a = (u - soft_clip(u, P.deadband)) / P.u_max;
        const double w = qd / P.omega0;
        const double i0 = a - w;
        const double volts = 1.0 - P.sag * std::fabs(a * i0);
        double i = a * volts - w;
        if (P.i_lim > 0.0) {
            if (i < -P.i_lim) i = -P.i_lim;
            if (i > P.i_lim) i = P.i_lim;
        }
        return i;
    }

    double stribeck(double qd, double t) const {
        const double r = qd / P.v_st;
        return P.tau_st * std::exp(-(r * r)) * t;
    }

    static double saturate(double u, double u_max) {
        if (u < -u_max) u = -u_max;  // min(max(u, -u_max), u_max)
        if (u > u_max) u = u_max;
        return u;
    }

    // q̈ at (q, q̇) for the duty u, saturated at ±u_max as the bridge does (rigid drive train).
    double accel(double q, double qd, double u) const {
        u = saturate(u, P.u_max);
        const double t = std::tanh(qd / P.v_s);
        const double torque = P.tau_s * current(u, qd) - P.b * qd - P.tau_c * t -
                              stribeck(qd, t) - spring_torque(q);
        return torque / inertia_;
    }

    // fpic_jax.DCMotor.substep: one step h of the two-mass plant with backlash.
    void substep(double u) {
        u = saturate(u, P.u_max);
        const double gap = q_m_ - q_, half = 0.5 * P.backlash;
        double a, b;
        hyperbolas(gap, half, a, b);
        const double touch = 1.0 - 0.5 * ((gap + half) / a - (gap - half) / b);
        const double mesh = P.k_g * (gap - 0.5 * (a - b)) + P.c_g * touch * (qd_m_ - qd_);
        const double t = std::tanh(qd_m_ / P.v_s);
        const double friction = P.b * qd_m_ + P.tau_c * t + stribeck(qd_m_, t);
        const double qdd_m = (P.tau_s * current(u, qd_m_) - friction - mesh) / P.J;
        const double qdd = (mesh - spring_torque(q_)) / P.theta_w;
        qd_m_ = qd_m_ + h_ * qdd_m;
        qd_ = qd_ + h_ * qdd;
        q_m_ = q_m_ + h_ * qd_m_;
        q_ = q_ + h_ * qd_;
    }

    // One control period with u held (semi-implicit Euler sub-steps).
    void integrate(double u) {
        if (P.backlash > 0.0) {
            for (int k = 0; k < substeps_; ++k) substep(u);
            return;
        }
        if (substeps_ == 1) {
            const double qdd = accel(q_, qd_, u);
            qd_ = qd_ + h_ * qdd;
            q_ = q_ + h_ * qd_;
            return;
        }
        for (int k = 0; k < substeps_; ++k) {
            qd_ = qd_ + h_ * accel(q_, qd_, u);
            q_ = q_ + h_ * qd_;
        }
    }

    double q() const { return q_; }
    double qd() const { return qd_; }
    double q_m() const { return q_m_; }

private:
    MotorParams P;
    double inertia_, spring_, l2_, two_lelt_;
    double h_ = 0.0005;
    int substeps_ = 8;
    double q_ = 0.0, qd_ = 0.0;
    double q_m_ = 0.0, qd_m_ = 0.0;  // the backlash plant's motor side
};

}  // namespace qemu_rig
