// The rig's safety limits, as hardware/rig_model.py (RigActuator, Experiment.advance) and the
// emulator's watchdog: whatever the gains, the duty is clamped to ±pwm_limit, drive that would
// push |q̇| beyond vel_limit or |q| beyond pos_limit further is cut to 0 (braking is allowed),
// a non-finite request gives 0. They act on what the board measures (encoder q, IIR q̇).
#pragma once
#include <cstdint>

#include "messages.hpp"

namespace fpic {

template <typename T>
struct RigLimits {
    T pwm_limit;  // [PWM]
    T vel_limit;  // [rad/s]
    T pos_limit;  // [rad]
};

constexpr double kPwmFullScale = 255.0;  // the bridge's range (the plant's u_max: SATURATED)
constexpr double kMaxError = 100.0;      // |e| [rad] above which the run is diverged (fpic_jax)

template <typename T>
inline bool is_finite(T v) {
    return v == v && v - v == v - v;
}

// RigActuator.force: the duty applied, from the measured q, q̇ and the requested q̈Def.
template <typename T>
T limit_pwm(const RigLimits<T>& lim, T q, T qd, T qdd_def) {
    T u = is_finite(qdd_def) ? qdd_def : T(0);
    if (u > lim.pwm_limit) u = lim.pwm_limit;
    if (u < -lim.pwm_limit) u = -lim.pwm_limit;
    const bool vel_out = (qd > lim.vel_limit && u > T(0)) || (qd < -lim.vel_limit && u < T(0));
    const bool pos_out = (q > lim.pos_limit && u > T(0)) || (q < -lim.pos_limit && u < T(0));
    return (vel_out || pos_out) ? T(0) : u;
}

// The rig's own flags of one sample (Experiment.advance): PWM_LIMITED, VEL_LIMITED, POS_LIMIT.
template <typename T>
std::uint16_t limit_flags(const RigLimits<T>& lim, T q, T qd, T qdd_def) {
    std::uint16_t f = 0;
    const T aq = q < T(0) ? -q : q, aqd = qd < T(0) ? -qd : qd;
    const T au = qdd_def < T(0) ? -qdd_def : qdd_def;
    if (au > lim.pwm_limit) f |= kFlagPwmLimited;
    if (aqd > lim.vel_limit) f |= kFlagVelLimited;
    if (aq > lim.pos_limit) f |= kFlagPosLimit;
    return f;
}

// The watchdog: during an experiment, no frame from the host for more than timeout_us ends it
// (END | WATCHDOG). Times from the board's micros(), wrapping at 2^32.
struct Watchdog {
    std::uint32_t last_rx_us = 0;
    std::uint32_t timeout_us = 500000;

    void feed(std::uint32_t now_us) { last_rx_us = now_us; }
    bool expired(std::uint32_t now_us) const {
        return std::uint32_t(now_us - last_rx_us) > timeout_us;
    }
};

}  // namespace fpic
