"""fpic-jax: differentiable fixed-point-iteration adaptive control in JAX.

The paper's controller (Varga, Tar, Horváth: WSPD feedback inside fixed-point-iteration adaptive
control with abstract rotations) and its peers, as pure functions of traced parameters:
``simulate(loop, params)`` is jit/grad/vmap-able with respect to every real parameter.

float64 is switched on at import (second differences over δt² need it); set the environment
variable ``FPIC_JAX_X64=0`` before importing to leave JAX's default alone, and use
``ClosedLoop(dtype="float32")`` for single precision.

On CPU, XLA runs each small op of a scanned step as its own thread-pool task, and that dispatch,
not the arithmetic, dominates a control loop. Unless ``FPIC_JAX_FUSE_LOOPS=0``, importing
fpic_jax appends ``xla_cpu_small_while_loop_byte_threshold`` to ``XLA_FLAGS`` so that XLA compiles
a whole ``lax.scan`` into one kernel (bit-identical results; 4–8× faster rollouts, 4–14× faster
gradients, see bench/). It only takes effect if no JAX computation has run yet in the process.
"""

import os as _os

_FUSE_FLAG = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000000"
if _os.environ.get("FPIC_JAX_FUSE_LOOPS", "1") != "0":
    _flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_small_while_loop_byte_threshold" not in _flags:
        _os.environ["XLA_FLAGS"] = f"{_flags} {_FUSE_FLAG}".strip()

import jax as _jax

if _os.environ.get("FPIC_JAX_X64", "1") != "0":
    _jax.config.update("jax_enable_x64", True)

from ._batch import (
    HOST_DEVICES_ENV,
    batch_mesh,
    map_batch,
    split_varying,
    use_host_devices,
)
from ._batch import apply_host_devices_env as _apply_host_devices_env
from ._dc_motor import (
    LOADS,
    DCMotor,
    MotorParams,
    dc_motor,
    dc_motor_backlash,
    dc_motor_effects,
    friction,
    motor_params,
    motor_plant,
    spring_torque,
)
from ._deformation import (
    DEFORMATIONS,
    DeformationStep,
    LinearFPI,
    NoDeformation,
    Rotation,
    augment,
    rotate,
    rotation_matrix,
)
from ._effects import (
    contact,
    drive_current,
    soft_clip,
    soft_deadzone,
    stribeck,
)
from ._filters import butterworth_lowpass, third_order_spectral_radius
from ._gains import (
    GAINS_SCHEMA_VERSION,
    control_params_from_gains,
    load_gains,
    make_gains_record,
    save_gains,
    save_gains_or_print,
    validate_gains,
)
from ._jit import ThrowUnderJitWarning, jit, simulation_errors
from ._kernel_soe import Soe, SoeState
from ._kernel_taps import (
    Taps,
    TapsParams,
    taps_from_logits,
    taps_logits,
    taps_roughness,
    taps_second_differences,
)
from ._kernels import (
    KERNEL_NAMES,
    SOE_TOL,
    Exact,
    FractionalLaw,
    PowerLaw,
    kernel_label,
    make_kernel,
    soe_order,
    weighted_sums,
)
from ._kinematic import (
    BLOCKS,
    FOCTC,
    PID,
    WS,
    WSPD,
    BlockInput,
    block_kernel,
    default_kernel_params,
    ramp_gains,
    with_kernel,
)
from ._log_file import ExperimentLog, LogError, load_log, make_log, write_log
from ._loop import (
    ClosedLoop,
    LoopState,
    Rollout,
    StepInputs,
    Trajectory,
    initial_state,
    rollout,
    step,
    step_inputs,
    unpack_records,
)
from ._memory import (
    check_memory,
    estimate_memory,
    memory_limit,
    require_memory,
)
from ._metrics import (
    OSCILLATION_HZ,
    PAPER_SETPOINT_BAND,
    PAPER_TRACKING_WINDOW,
    RotationStats,
    SetpointMetrics,
    TrackingMetrics,
    chattering,
    control_effort,
    format_table,
    oscillation_share,
    rotation_angle_stats,
    segment_bounds,
    setpoint_metrics,
    smooth_max,
    soft_overshoot,
    tracking_metrics,
)
from ._model import Affine, AffineParams, Identity, InverseDynamics
from ._model_file import (
    MODEL_SCHEMA_VERSION,
    load_model,
    make_model_record,
    model_loop_overrides,
    model_overrides,
    save_model,
    spring_ratio,
    validate_model,
)
from ._model_presets import MODEL_PRESETS, preset_path, resolve_model
from ._params import ControlParams, LoopParams, SensingParams
from ._parts import Block, Deformation, Model, Plant, Reference, Sensing
from ._plant import LagrangianPlant, PlantState, integrate, plant_state
from ._puma3 import PUMA_APPROX, PUMA_EXACT, PumaParams, puma3
from ._reference import (
    PUMA_TRAJECTORY,
    RIG_SETPOINTS,
    RIG_TRAJECTORY,
    Cosine,
    CosineParams,
    CustomReference,
    GrowingSinusoid,
    SetpointParams,
    Setpoints,
    SinusoidParams,
    sample,
)
from ._run_metrics import RunMetrics, SetpointRun, default_window, run_metrics
from ._scenarios import (
    CONTROLLERS,
    DEFORMATION_NAMES,
    MOTOR_CONTROL,
    PUMA_CONTROL,
    motor_scenario,
    puma_scenario,
    with_kernel_choice,
    with_overrides,
)
from ._sensing import SENSING, EncoderSensing, ExactSensing, Measurement, NoisySensing, quantise
from ._signals import Terminated
from ._simulate import simulate, simulate_batch, stack_params
from ._spec import (
    AGGREGATIONS,
    EXCITATIONS,
    EXPERIMENTS,
    GAINS_KERNEL_KINDS,
    LOAD_NAMES,
    PARAMS,
    PLANT_JOINTS,
    PLANTS,
    RIG_EXPERIMENTS,
    Param,
    Registry,
)
from ._status import ERROR_MASK, SimulationError, Status, describe, is_error
from ._validation import check_param, validate, validate_sensing
from ._weights import Ring, forgetting_weights, fractional_weights

__version__ = "0.1.0"

_apply_host_devices_env()  # FPIC_JAX_HOST_DEVICES=N (opt-in): N CPU devices, before JAX starts

__all__ = [
    "HOST_DEVICES_ENV",
    "batch_mesh",
    "map_batch",
    "split_varying",
    "use_host_devices",
    # kernels of the weighted sums (issue 12)
    "KERNEL_NAMES",
    "SOE_TOL",
    "Exact",
    "FractionalLaw",
    "PowerLaw",
    "Soe",
    "SoeState",
    "Ring",
    "Taps",
    "TapsParams",
    "block_kernel",
    "default_kernel_params",
    "kernel_label",
    "make_kernel",
    "soe_order",
    "weighted_sums",
    "taps_from_logits",
    "taps_logits",
    "taps_roughness",
    "taps_second_differences",
    "with_kernel",
    "with_kernel_choice",
    "GAINS_SCHEMA_VERSION",
    # the experiment log file (identification's input; re-exported by tuning)
    "ExperimentLog",
    "LogError",
    "load_log",
    "make_log",
    "write_log",
    "GAINS_KERNEL_KINDS",
    "AGGREGATIONS",
    "RunMetrics",
    "SetpointRun",
    "control_params_from_gains",
    "default_window",
    "load_gains",
    "make_gains_record",
    "run_metrics",
    "save_gains",
    "save_gains_or_print",
    "validate_gains",
    "MODEL_SCHEMA_VERSION",
    "MODEL_PRESETS",
    "preset_path",
    "resolve_model",
    "load_model",
    "make_model_record",
    "model_loop_overrides",
    "model_overrides",
    "save_model",
    "spring_ratio",
    "validate_model",
    "LoopState",
    "StepInputs",
    "initial_state",
    "step_inputs",
    "unpack_records",
    "Affine",
    "AffineParams",
    "BLOCKS",
    "BlockInput",
    "CONTROLLERS",
    "ClosedLoop",
    "ControlParams",
    "Cosine",
    "CosineParams",
    "CustomReference",
    "DCMotor",
    "DEFORMATIONS",
    "Block",
    "Deformation",
    "DeformationStep",
    "Model",
    "Plant",
    "Reference",
    "Sensing",
    "DEFORMATION_NAMES",
    "ERROR_MASK",
    "EncoderSensing",
    "ExactSensing",
    "FOCTC",
    "GrowingSinusoid",
    "Identity",
    "InverseDynamics",
    "LOADS",
    "LagrangianPlant",
    "LinearFPI",
    "LoopParams",
    "MOTOR_CONTROL",
    "Measurement",
    "MotorParams",
    "NoDeformation",
    "NoisySensing",
    "EXCITATIONS",
    "EXPERIMENTS",
    "RIG_EXPERIMENTS",
    "LOAD_NAMES",
    "PARAMS",
    "PLANT_JOINTS",
    "PLANTS",
    "PID",
    "Param",
    "Registry",
    "PUMA_APPROX",
    "PUMA_CONTROL",
    "PUMA_EXACT",
    "PUMA_TRAJECTORY",
    "PlantState",
    "PumaParams",
    "RIG_SETPOINTS",
    "RIG_TRAJECTORY",
    "Rollout",
    "Rotation",
    "SENSING",
    "SensingParams",
    "SetpointParams",
    "Setpoints",
    "sample",
    "SimulationError",
    "Terminated",
    "ThrowUnderJitWarning",
    "jit",
    "simulation_errors",
    "SinusoidParams",
    "Status",
    "Trajectory",
    "WS",
    "WSPD",
    "augment",
    "butterworth_lowpass",
    "dc_motor",
    "describe",
    "forgetting_weights",
    "fractional_weights",
    "integrate",
    "is_error",
    "motor_params",
    "motor_plant",
    "motor_scenario",
    "dc_motor_backlash",
    "dc_motor_effects",
    "friction",
    "contact",
    "drive_current",
    "soft_clip",
    "soft_deadzone",
    "stribeck",
    "plant_state",
    "puma3",
    "puma_scenario",
    "quantise",
    "ramp_gains",
    "rollout",
    "rotate",
    "rotation_matrix",
    "simulate",
    "simulate_batch",
    "check_memory",
    "estimate_memory",
    "memory_limit",
    "require_memory",
    "spring_torque",
    "stack_params",
    "step",
    "third_order_spectral_radius",
    "validate",
    "check_param",
    "validate_sensing",
    "with_overrides",
    "OSCILLATION_HZ",
    "PAPER_SETPOINT_BAND",
    "PAPER_TRACKING_WINDOW",
    "RotationStats",
    "SetpointMetrics",
    "TrackingMetrics",
    "chattering",
    "control_effort",
    "format_table",
    "oscillation_share",
    "rotation_angle_stats",
    "segment_bounds",
    "setpoint_metrics",
    "smooth_max",
    "soft_overshoot",
    "tracking_metrics",
]
