// Generated from the parameter registry fpic_jax.PARAMS by `python -m hardware.firmware.generate`:
// do not edit (change fpic_jax/_spec.py and rerun it; `--check` tests it is fresh).
#pragma once
#include <cstddef>
#include <cstdint>

#include "param_spec.hpp"

// The firmware law's real parameters (ControllerParams<T>, fpic_params), in this order.
#define FPIC_FIRMWARE_REALS(X) \
    X(dt) /* control period δt [s] */ \
    X(Lambda) /* error decay rate Λ [1/s] */ \
    X(lam) /* derivative decay rate λ [1/s] */ \
    X(p) /* forgetting sharpness */ \
    X(eps) /* Eq. 34 weight offset ε */ \
    X(lambda_a) /* rotation factor λ_a */ \
    X(R) /* rotation radius [rad/s² | PWM] */ \
    X(qdd_max) /* deformation output limit q̈_max [rad/s² | PWM] */ \
    X(eps_rot) /* Algorithm 1 singularity guard ε_rot [rad/s² | PWM] */ \
    X(ramp_steps) /* gain ramp length (0 = off) S^max [steps] */ \
    X(f_c) /* IIR cut-off [Hz] */ \
    X(resolution) /* encoder quantum [rad] */ \
    X(pwm_limit) /* output clamp |PWM| [PWM] */

// Those of them in the rig's table (index kP_<name>): what a START copies from it.
#define FPIC_FIRMWARE_TABLE_REALS(X) \
    X(dt) /* control period δt [s] */ \
    X(Lambda) /* error decay rate Λ [1/s] */ \
    X(lam) /* derivative decay rate λ [1/s] */ \
    X(p) /* forgetting sharpness */ \
    X(eps) /* Eq. 34 weight offset ε */ \
    X(lambda_a) /* rotation factor λ_a */ \
    X(R) /* rotation radius [rad/s² | PWM] */ \
    X(qdd_max) /* deformation output limit q̈_max [rad/s² | PWM] */ \
    X(eps_rot) /* Algorithm 1 singularity guard ε_rot [rad/s² | PWM] */ \
    X(ramp_steps) /* gain ramp length (0 = off) S^max [steps] */ \
    X(f_c) /* IIR cut-off [Hz] */ \
    X(pwm_limit) /* output clamp |PWM| [PWM] */

namespace fpic {

constexpr std::size_t kBuffer = 2000;  // history buffer of the board: the largest H

namespace schema {
inline constexpr const char* kControllers[] = {"pid", "ws", "wspd", "foctc"};
inline constexpr const char* kDeformations[] = {"rotation", "linear", "none"};
inline constexpr double kDtChoices[] = {0.001, 0.0015, 0.002, 0.004};
}  // namespace schema

// Indices of the parameters in the rig's table (the wire order).
enum ParamIndex : std::uint8_t {
    kP_controller = 0,
    kP_deformation,
    kP_dt,
    kP_H,
    kP_Lambda,
    kP_lam,
    kP_p,
    kP_eps,
    kP_lambda_a,
    kP_R,
    kP_qdd_max,
    kP_eps_rot,
    kP_alpha,
    kP_ramp_steps,
    kP_Lambda2,
    kP_fo_alpha,
    kP_f_c,
    kP_pwm_limit,
    kP_vel_limit,
    kP_pos_limit,
    kP_watchdog_ms,
    kP_exc_amp,
    kP_exc_f0,
    kP_exc_f1,
    kParamCount
};

// default_schema() of hardware/params_table.py: the rig's entries of fpic_jax.PARAMS.
inline constexpr ParamSpec kSchema[kParamCount] = {
    {"controller", kKindEnum, "", 0.0, true, 3.0, true, 2.0, 4, schema::kControllers, nullptr},
    {"deformation", kKindEnum, "", 0.0, true, 2.0, true, 0.0, 3, schema::kDeformations, nullptr},
    {"dt", kKindChoice, "s", 0.001, true, 0.004, true, 0.004, 4, nullptr, schema::kDtChoices},
    {"H", kKindInt, "steps", 1.0, true, 2000.0, true, 350.0, 0, nullptr, nullptr},
    {"Lambda", kKindFloat, "1/s", 0.0, false, kInf, false, 25.0, 0, nullptr, nullptr},
    {"lam", kKindFloat, "1/s", 0.0, false, kInf, false, 95.0, 0, nullptr, nullptr},
    {"p", kKindFloat, "1", 0.0, true, kInf, false, 1.0, 0, nullptr, nullptr},
    {"eps", kKindFloat, "1", 0.0, false, kInf, false, 0.1, 0, nullptr, nullptr},
    {"lambda_a", kKindFloat, "1", 0.0, false, 1.0, true, 1.0, 0, nullptr, nullptr},
    {"R", kKindFloat, "PWM", 0.0, false, kInf, false, 1000000.0, 0, nullptr, nullptr},
    {"qdd_max", kKindFloat, "PWM", 0.0, false, kInf, false, 255.0, 0, nullptr, nullptr},
    {"eps_rot", kKindFloat, "PWM", 0.0, false, kInf, false, 1e-12, 0, nullptr, nullptr},
    {"alpha", kKindFloat, "1", 0.0, false, kInf, false, 1.0, 0, nullptr, nullptr},
    {"ramp_steps", kKindFloat, "steps", 0.0, true, kInf, false, 0.0, 0, nullptr, nullptr},
    {"Lambda2", kKindFloat, "1/s", 0.0, false, kInf, false, 15.0, 0, nullptr, nullptr},
    {"fo_alpha", kKindFloat, "1", 0.0, true, 1.0, true, 0.8, 0, nullptr, nullptr},
    {"f_c", kKindFloat, "Hz", 0.0, false, kInf, false, 15.0, 0, nullptr, nullptr},
    {"pwm_limit", kKindFloat, "PWM", 0.0, true, 255.0, true, 255.0, 0, nullptr, nullptr},
    {"vel_limit", kKindFloat, "rad/s", 0.0, false, 50.0, true, 12.0, 0, nullptr, nullptr},
    {"pos_limit", kKindFloat, "rad", 0.0, false, 1000.0, true, 20.0, 0, nullptr, nullptr},
    {"watchdog_ms", kKindInt, "ms", 20.0, true, 60000.0, true, 500.0, 0, nullptr, nullptr},
    {"exc_amp", kKindFloat, "PWM", 0.0, true, 255.0, true, 60.0, 0, nullptr, nullptr},
    {"exc_f0", kKindFloat, "Hz", 0.0, false, 500.0, true, 0.2, 0, nullptr, nullptr},
    {"exc_f1", kKindFloat, "Hz", 0.0, false, 500.0, true, 8.0, 0, nullptr, nullptr},
};

}  // namespace fpic
