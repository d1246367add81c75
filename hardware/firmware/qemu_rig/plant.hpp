// The emulated motor inside the qemu rig image: a C++ port of hardware/rig_model.py MotorPlant
// (itself the plain-float mirror of fpic_jax's DCMotor and integrate), one joint, in double,
// the same expressions in the same order. Loads as fpic_jax.motor_params("none" | "1" | "2"):
// only the spring stiffness D_s differs (0, 1611, 822 N/m); the test checks every constant
// against fpic_jax.
#pragma once
#include <cmath>

namespace qemu_rig {

struct MotorParams {
    double J, tau_s, omega0, b, tau_c, v_s, theta_w, D_s, l_e, l_t, l_r0, u_max;
};

constexpr MotorParams motor_params(int load) {
    // J, tau_s, omega0, b, tau_c, v_s, theta_w, D_s, l_e, l_t, l_r0, u_max
    return {0.02,  4.41, 8.69, 0.005, 0.03, 0.05,
            0.002, load == 1 ? 1611.0 : load == 2 ? 822.0 : 0.0,
            0.01,  0.05, 0.04, 255.0};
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

    // The shaft at q [rad], at rest (the bench homes it before an experiment).
    void home(double q) {
        q_ = q;
        qd_ = 0.0;
    }

    // q̈ at (q, q̇) for the duty u, saturated at ±u_max as the bridge does.
    double accel(double q, double qd, double u) const {
        if (u < -P.u_max) u = -P.u_max;  // min(max(u, -u_max), u_max)
        if (u > P.u_max) u = P.u_max;
        const double L = std::sqrt(l2_ - two_lelt_ * std::cos(q));
        const double spring = spring_ * std::sin(q) * (1.0 - P.l_r0 / L);
        const double torque = P.tau_s * (u / P.u_max - qd / P.omega0) - P.b * qd -
                              P.tau_c * std::tanh(qd / P.v_s) - spring;
        return torque / inertia_;
    }

    // One control period with u held (semi-implicit Euler sub-steps).
    void integrate(double u) {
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

private:
    MotorParams P;
    double inertia_, spring_, l2_, two_lelt_;
    double h_ = 0.0005;
    int substeps_ = 8;
    double q_ = 0.0, qd_ = 0.0;
};

}  // namespace qemu_rig
