"""The parameter registry: every named parameter of the project, its facts stated once.

Each :class:`Param` holds a parameter's name, group, symbol, unit, valid interval, meaning,
kind (real, integer, enumeration, choice), whether gradient tuning may turn it and its default
tuning interval, its defaults (generic and per scenario), and where it lives on the board.
Everything else is derived from :data:`PARAMS`: the parameter pytrees
(:class:`~fpic_jax.ControlParams`, :class:`~fpic_jax.SensingParams`,
:class:`~fpic_jax.MotorParams`, :class:`~fpic_jax.PumaParams`), validation and its messages,
the ``--set`` keys and help tables of the CLI, the tuners' spaces, the gains file format, the
rig's parameter table, the ctypes bindings and the firmware's generated
``core/params_generated.hpp``.

Groups:

* ``"loop"``: static structure set through the scenario constructors (δt, horizon, ...);
* ``"control"``: the controller (kinematic block + deformation), fields of ``ControlParams``;
* ``"sensing"``: fields of ``SensingParams``; ``parts`` names the sensing that uses each;
* ``"plant"``: physical constants, fields of the plant's parameter pytree (``parts`` = plant);
* ``"rig"``: settings of the motor rig's board only (output limits, watchdog, its block and
  deformation choice).

Scenario keys of :attr:`Param.defaults`: ``"puma3"`` (Section 5), ``"puma3-model"`` (the
controller's approximate arm model of Table I), ``"dc-motor"`` (Section 6) and
``"dc-motor/<variant>"`` for a default specific to a controller or an experiment. Pure Python
(no JAX), so the CLI's help and the firmware generator stay fast.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from typing import Any

GROUPS = ("loop", "control", "sensing", "plant", "rig")
KINDS = ("real", "integer", "enum", "choice")

#: Kinematic blocks, in the rig's enumeration order (``fpic_jax.BLOCKS`` has the same keys).
CONTROLLERS = ("pid", "ws", "wspd", "foctc")
#: Deformations, in the rig's enumeration order (``fpic_jax.DEFORMATIONS`` has the same keys).
DEFORMATIONS = ("rotation", "linear", "none")
#: The paper's plants.
PLANTS = ("puma3", "dc-motor")
#: Joints of each built-in plant (the length of a per-joint gain).
PLANT_JOINTS = {"puma3": 3, "dc-motor": 1}
#: The motor rig's experiments (Table IV's trajectory, Table III's set-points).
EXPERIMENTS = ("trajectory", "setpoints")
#: The rig's open-loop identification experiments (PWM from the excitation generator).
EXCITATIONS = ("chirp", "prbs", "steps", "ramp", "reversals")
#: Every experiment the rig runs, in wire order (START's experiment byte = position).
RIG_EXPERIMENTS = EXPERIMENTS + EXCITATIONS
#: The motor rig's spring loads (Eq. 37; ``fpic_jax.LOADS`` holds their spring constants).
LOAD_NAMES = ("none", "1", "2")
#: Which sensing each paper plant uses (the arm switches to ``noisy`` when σ > 0).
PLANT_SENSING = {"puma3": ("exact", "noisy"), "dc-motor": ("encoder",)}
#: History buffer of the motor rig's board [samples]: the largest H it runs (firmware 1.2:
#: 2000, core/weights.hpp kMaxHistory; the board's cost model bounds H further at short δt).
RIG_BUFFER = 2000
#: Control periods the board's timer supports [s] (the paper: 1.5 ms PID, 4 ms WSPD).
RIG_DT_CHOICES = (0.001, 0.0015, 0.002, 0.004)
#: Kernels of the weighted sums (``fpic_jax._kernels``; issue 12), in this order.
KERNELS = ("exact", "soe", "taps")
#: Kernel kinds of a gains record's ``kernel`` field and of the rig's table, by wire index
#: (``hardware/params_table.py``, ``core/kernel.hpp``): the paper's weights of (p, ε, H), a sum
#: of exponentials, free taps.
GAINS_KERNEL_KINDS = ("paper", "soe", "taps")
#: How a task's cost is aggregated over its scenarios (``tuning.aggregate``, ``fpic tune
#: --aggregation``, a gains record's ``objective.aggregation``).
AGGREGATIONS = ("mean", "smooth_max", "cvar", "max")

_INF = math.inf


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter and all its facts.

    Attributes:
        name: identifier (a pytree field, a ``--set`` key, a rig table name).
        group: one of :data:`GROUPS`.
        symbol: the paper's symbol (``"Λ"``), or ``""``.
        unit: SI unit (``"1/s"``), ``"1"`` for dimensionless, ``""`` for enumerations.
        meaning: a few words, without the symbol or unit (``"error decay rate"``).
        lo, lo_inc, hi, hi_inc: the valid interval and whether each end is included.
        kind: ``"real"``, ``"integer"`` (integer-valued; stored as a float in the pytrees),
            ``"enum"`` (an index into ``choices``) or ``"choice"`` (one of ``choices``).
        default: the generic default (the pytree's field default), or ``None`` (required).
        defaults: per-scenario defaults (see the module docstring).
        tunable: whether gradient tuning may turn it (reals only).
        bounds: default tuning interval ``(lo, hi)`` (tunable parameters).
        parts: the parts that use it (a sensing's or a plant's name); ``()`` = all.
        rig_index: its index in the motor rig's parameter table (the wire order, fixed once
            given: a new entry takes the next free index), or ``None`` (not on the rig).
        rig_unit, rig_hi: the unit and upper bound on the rig where they differ (R in PWM;
            H ≤ the board's buffer).
        rig_choices: the only values the rig accepts (δt: the board timer's periods).
        firmware: whether the firmware controller's law reads it (``ControllerParams`` of
            ``core/controller.hpp``, generated).
        choices: the names (enum) or values (choice).
        per_joint: a gain the law applies joint by joint, so it may be a vector ``(n,)`` (one
            value per joint; tuned as ``Lambda@0``, ``Lambda@1``, ...) as well as a scalar.
    """

    name: str
    group: str
    symbol: str
    unit: str
    meaning: str
    lo: float = 0.0
    lo_inc: bool = False
    hi: float = _INF
    hi_inc: bool = False
    kind: str = "real"
    default: Any = None
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    tunable: bool = False
    bounds: tuple[float, float] | None = None
    parts: tuple[str, ...] = ()
    rig_index: int | None = None
    rig_unit: str | None = None
    rig_hi: float | None = None
    rig_choices: tuple = ()
    firmware: bool = False
    choices: tuple = ()
    per_joint: bool = False

    @property
    def integer(self) -> bool:
        return self.kind in ("integer", "enum")

    @property
    def label(self) -> str:
        """``"error decay rate Λ [1/s]"``: meaning, symbol and unit, for messages and help."""
        text = self.meaning + (f" {self.symbol}" if self.symbol not in ("", self.name) else "")
        return text + (f" [{self.unit}]" if self.unit not in ("", "1") else "")

    @property
    def interval(self) -> tuple[float, bool, float, bool]:
        return (self.lo, self.lo_inc, self.hi, self.hi_inc)

    def interval_text(self) -> str:
        """``"(0, inf)"``, ``"[0, 1]"``, ``"{pid, ws}"``."""
        if self.kind == "enum":
            return "{" + ", ".join(self.choices) + "}"
        if self.kind == "choice":
            return "{" + ", ".join(f"{c:g}" for c in self.choices) + "}"
        return interval_text(self.lo, self.lo_inc, self.hi, self.hi_inc)

    def contains(self, value: float) -> bool:
        """Whether the number ``value`` is valid (interval, integrality, choices)."""
        if not math.isfinite(value):
            return False
        if self.kind == "enum":
            return value == int(value) and 0 <= value < len(self.choices)
        if self.kind == "choice":
            return value in self.choices
        if self.kind == "integer" and value != int(value):
            return False
        ok_lo = value >= self.lo if self.lo_inc else value > self.lo
        ok_hi = value <= self.hi if self.hi_inc else value < self.hi
        return ok_lo and ok_hi

    def default_for(self, scenario: str | None = None, variant: str | None = None):
        """The default in ``scenario`` (``"<scenario>/<variant>"`` first: a controller or an
        experiment), else the generic one."""
        if scenario is not None:
            if variant is not None and f"{scenario}/{variant}" in self.defaults:
                return self.defaults[f"{scenario}/{variant}"]
            if scenario in self.defaults:
                return self.defaults[scenario]
        return self.default


def interval_text(lo: float, lo_inc: bool, hi: float, hi_inc: bool) -> str:
    return f"{'[' if lo_inc else '('}{lo:g}, {hi:g}{']' if hi_inc else ')'}"


class Registry(Mapping):
    """An ordered, read-only mapping ``name -> Param`` with views by group and part."""

    def __init__(self, params):
        self._params = {}
        for p in params:
            if p.name in self._params:
                raise ValueError(f"parameter {p.name!r} is registered twice")
            if p.group not in GROUPS or p.kind not in KINDS:
                raise ValueError(f"parameter {p.name!r}: bad group {p.group!r} or kind {p.kind!r}")
            if p.tunable and (p.kind != "real" or p.bounds is None):
                raise ValueError(f"parameter {p.name!r}: a tunable parameter is real with bounds")
            self._params[p.name] = p
        indices = sorted(p.rig_index for p in self._params.values() if p.rig_index is not None)
        if indices != list(range(len(indices))):
            raise ValueError(f"rig indices must be 0..{len(indices) - 1}, each once; got {indices}")

    def __getitem__(self, name: str) -> Param:
        try:
            return self._params[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}; registered: {', '.join(self)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self._params)

    def __len__(self) -> int:
        return len(self._params)

    def group(self, group: str, part: str | None = None) -> tuple[Param, ...]:
        """The parameters of ``group`` (used by ``part``, when given), in registry order."""
        if group not in GROUPS:
            raise ValueError(f"group must be one of {', '.join(GROUPS)}; got {group!r}")
        return tuple(
            p
            for p in self._params.values()
            if p.group == group and (part is None or not p.parts or part in p.parts)
        )

    def names(self, group: str, part: str | None = None) -> tuple[str, ...]:
        return tuple(p.name for p in self.group(group, part))

    def tunable(self) -> tuple[Param, ...]:
        """Every parameter gradient tuning may turn (control and sensing reals)."""
        return tuple(p for p in self._params.values() if p.tunable)

    def rig_table(self) -> tuple[Param, ...]:
        """The rig's table entries in wire order (:attr:`Param.rig_index`)."""
        return tuple(sorted((p for p in self._params.values() if p.rig_index is not None),
                            key=lambda p: p.rig_index))

    def firmware_reals(self) -> tuple[Param, ...]:
        """Real parameters of the firmware controller's law, in ``fpic_params`` order."""
        return tuple(p for p in self._params.values() if p.firmware and p.kind == "real")

    def defaults(self, group: str, scenario: str | None = None, part: str | None = None,
                 variant: str | None = None) -> dict[str, Any]:
        """``{name: default}`` of a group in ``scenario`` (generic defaults otherwise)."""
        return {p.name: p.default_for(scenario, variant) for p in self.group(group, part)}


def _ctl(name, symbol, unit, meaning, default, puma, motor, bounds=None, **kw) -> Param:
    defaults = {"puma3": puma, "dc-motor": motor, **kw.pop("defaults", {})}
    return Param(name, "control", symbol, unit, meaning, default=default, defaults=defaults,
                 tunable=bounds is not None, bounds=bounds, **kw)


def _plant(name, symbol, unit, meaning, default, part, valid=(0.0, _INF), lo_inc=False,
           **kw) -> Param:
    """A plant constant; ``valid``: what such a plant can physically have, ``(lo, hi]`` (``[lo``
    with ``lo_inc``): every entry point refuses a value outside it, naming it (a model file,
    ``--set``, ``simulate``, an identification's start), as for the gains."""
    lo, hi = valid
    return Param(name, "plant", symbol, unit, meaning, lo=lo, lo_inc=lo_inc, hi=hi,
                 hi_inc=math.isfinite(hi), default=default, parts=(part,), **kw)


_PI = math.pi

#: The registry.
PARAMS = Registry(
    [
        # -- loop structure (scenario constructors) ----------------------------------------
        Param("controller", "rig", "", "", "kinematic block", 0, True, len(CONTROLLERS) - 1,
              True, kind="enum", default=2.0, choices=CONTROLLERS, rig_index=0),
        Param("deformation", "rig", "", "", "adaptive deformation", 0, True,
              len(DEFORMATIONS) - 1, True, kind="enum", default=0.0, choices=DEFORMATIONS,
              rig_index=1),
        Param("dt", "loop", "δt", "s", "control period", default=None,
              defaults={"puma3": 1e-3, "dc-motor/pid": 1.5e-3, "dc-motor": 4e-3},
              rig_index=2, rig_choices=RIG_DT_CHOICES, firmware=True),
        Param("T", "loop", "T", "s", "horizon (N = round(T/dt) steps)",
              defaults={"puma3": 10.0, "dc-motor/trajectory": 45.0, "dc-motor/setpoints": 15.0}),
        Param("plant_dt", "loop", "", "s", "plant integration step (whole sub-steps)",
              default=5e-4, parts=("dc-motor",)),
        Param("h_max", "loop", "", "steps", "static history buffer length (default: H)", 1,
              True, kind="integer"),
        # -- control (ControlParams) --------------------------------------------------------
        _ctl("Lambda", "Λ", "1/s", "error decay rate", 12.0, 12.0, 25.0, (0.5, 500.0),
             defaults={"dc-motor/pid": 15.0}, rig_index=4, firmware=True, per_joint=True),
        _ctl("lam", "λ", "1/s", "derivative decay rate", 25.0, 25.0, 95.0, (0.5, 2000.0),
             rig_index=5, firmware=True, per_joint=True),
        _ctl("p", "p", "1", "forgetting sharpness", 2.0, 2.0, 1.0, (0.0, 4.0), lo_inc=True,
             rig_index=6, firmware=True),
        _ctl("eps", "ε", "1", "Eq. 34 weight offset", 0.1, 0.1, 0.1, (1e-3, 10.0),
             rig_index=7, firmware=True),
        _ctl("H", "H", "steps", "memory length (≤ h_max)", 200.0, 200.0, 350.0,
             kind="integer", lo=1.0, lo_inc=True, rig_index=3, rig_hi=float(RIG_BUFFER),
             firmware=True),
        _ctl("lambda_a", "λ_a", "1", "rotation factor", 0.06, 0.06, 1.0, (0.0, 1.0),
             hi=1.0, hi_inc=True, rig_index=8, firmware=True),
        _ctl("R", "R", "rad/s² | PWM", "rotation radius", 1e6, 1e6, 1e6, (1.0, 1e9),
             rig_index=9, rig_unit="PWM", firmware=True),
        _ctl("qdd_max", "q̈_max", "rad/s² | PWM", "deformation output limit", 1e5, 1e5, 255.0,
             (1e-3, 1e9), rig_index=10, rig_unit="PWM", firmware=True),
        _ctl("eps_rot", "ε_rot", "rad/s² | PWM", "Algorithm 1 singularity guard", 1e-12,
             1e-12, 1e-12, (1e-15, 1e-3), rig_index=11, rig_unit="PWM", firmware=True),
        _ctl("alpha", "α", "1", "linear FPI step", 0.06, 0.06, 1.0, (1e-4, 10.0), rig_index=12),
        _ctl("ramp_steps", "S^max", "steps", "gain ramp length (0 = off)", 0.0, 0.0, 0.0,
             (0.0, 5000.0), lo_inc=True, rig_index=13, firmware=True),
        _ctl("Lambda2", "Λ₂", "1/s", "FO-CTC derivative gain", 12.0, 12.0, 15.0, (0.5, 500.0),
             rig_index=14, per_joint=True),
        _ctl("fo_alpha", "α_FO", "1", "FO-CTC fractional order", 0.8, 0.8, 0.8, (0.0, 1.0),
             lo_inc=True, hi=1.0, hi_inc=True, rig_index=15),
        # -- sensing (SensingParams) --------------------------------------------------------
        Param("sigma", "sensing", "σ", "rad", "position noise std", lo_inc=True, default=0.0,
              parts=("noisy",)),
        Param("Lambda_f", "sensing", "Λ_f", "1/s", "Eq. 35 filter pole", default=400.0,
              tunable=True, bounds=(10.0, 450.0), parts=("noisy",)),
        Param("f_c", "sensing", "f_c", "Hz", "IIR cut-off", default=15.0, tunable=True,
              bounds=(1.0, 100.0), parts=("encoder",), rig_index=16, firmware=True),
        Param("resolution", "sensing", "", "rad", "encoder quantum",
              default=2.0 * _PI / 2096.0, parts=("encoder",), firmware=True),
        Param("dither", "sensing", "", "1", "encoder grid phase in counts (0 = aligned)", -0.5,
              True, 0.5, False, default=0.0, parts=("encoder",)),
        # -- the motor rig's plant (MotorParams, Eq. 37) -----------------------------------
        # (valid: what a motor can have, from a micro motor's rotor to a gearmotor's output)
        _plant("J", "J", "kg·m²", "reflected rotor + gearbox inertia", 0.02, "dc-motor",
               valid=(1e-10, 100.0)),
        _plant("tau_s", "τ_s", "N·m", "stall torque at full duty", 4.41, "dc-motor",
               valid=(1e-6, 1e4)),
        _plant("omega0", "ω₀", "rad/s", "no-load speed at full duty", 8.69, "dc-motor",
               valid=(1e-2, 1e5)),
        _plant("b", "b", "N·m·s/rad", "viscous friction", 0.005, "dc-motor", lo_inc=True,
               valid=(0.0, 1e3)),
        _plant("tau_c", "τ_c", "N·m", "Coulomb friction", 0.03, "dc-motor", lo_inc=True,
               valid=(0.0, 1e4)),
        _plant("v_s", "v_s", "rad/s", "Coulomb friction's tanh smoothing speed", 0.05,
               "dc-motor", valid=(1e-6, 1e3)),
        _plant("theta_w", "θ_w", "kg·m²", "coupling inertia of Eq. 37", 0.002, "dc-motor",
               lo_inc=True, valid=(0.0, 100.0)),
        _plant("D_s", "D_s", "N/m", "spring constant (0 = none; --load sets it)", 0.0,
               "dc-motor", lo_inc=True, valid=(0.0, 1e9)),
        _plant("l_e", "l_e", "m", "spring lever", 0.010, "dc-motor", valid=(1e-5, 10.0)),
        _plant("l_t", "l_t", "m", "spring mount distance", 0.050, "dc-motor",
               valid=(1e-5, 10.0)),
        _plant("l_r0", "l_r0", "m", "spring rest length", 0.040, "dc-motor", lo_inc=True,
               valid=(0.0, 10.0)),
        _plant("u_max", "u_max", "1", "PWM full scale", 255.0,
               "dc-motor", lo_inc=True, valid=(1.0, 1e6)),
        # -- issue 24: the bench's actuator effects (fpic_jax._effects; 0 = off, bit for bit) --
        _plant("deadband", "d_u", "PWM", "bridge deadband (no drive for |u| below it)", 0.0,
               "dc-motor", lo_inc=True, valid=(0.0, 254.0)),
        _plant("tau_st", "τ_st", "N·m", "static friction above Coulomb (breakaway τ_c + τ_st)",
               0.0, "dc-motor", lo_inc=True, valid=(0.0, 1e4)),
        _plant("v_st", "v_st", "rad/s", "Stribeck speed (static excess decays as exp(−(q̇/v_st)²))",
               0.5, "dc-motor", valid=(1e-6, 1e3)),
        _plant("sag", "s_V", "1", "supply sag: supply voltage lost at stall current, full duty",
               0.0, "dc-motor", lo_inc=True, valid=(0.0, 0.95)),
        _plant("i_lim", "i_lim", "1", "driver current limit, fraction of stall current (0 = none)",
               0.0, "dc-motor", lo_inc=True, valid=(0.0, 1e3)),
        _plant("backlash", "β", "rad", "gearbox backlash, total play (> 0: two-mass plant)", 0.0,
               "dc-motor", lo_inc=True, valid=(0.0, 0.5)),
        _plant("k_g", "k_g", "N·m/rad", "gear mesh stiffness (backlash plant)", 2000.0,
               "dc-motor", valid=(1e-3, 1e9)),
        _plant("c_g", "c_g", "N·m·s/rad", "gear mesh damping (backlash plant)", 0.5, "dc-motor",
               lo_inc=True, valid=(0.0, 1e6)),
        _plant("sharpness", "κ", "1",
               "smoothing of deadband and backlash (transition width = magnitude/κ)", 20.0,
               "dc-motor", valid=(1e-3, 1e6)),
        # -- the PUMA arm's plant (PumaParams, Table I: exact plant / approximate model) ---
        _plant("Theta1", "Θ₁", "kg·m²", "base inertia", None, "puma3",
               defaults={"puma3": 50.0, "puma3-model": 60.0}, valid=(1e-9, 1e6)),
        _plant("L2", "L₂", "m", "link 2 length", None, "puma3",
               defaults={"puma3": 1.0, "puma3-model": 1.5}, valid=(1e-4, 100.0)),
        _plant("L3", "L₃", "m", "link 3 length", None, "puma3",
               defaults={"puma3": 2.0, "puma3-model": 2.5}, valid=(1e-4, 100.0)),
        _plant("m2", "m₂", "kg", "link 2 mass", None, "puma3",
               defaults={"puma3": 10.0, "puma3-model": 25.0}, valid=(1e-6, 1e5)),
        _plant("m3", "m₃", "kg", "link 3 mass", None, "puma3",
               defaults={"puma3": 20.0, "puma3-model": 25.0}, valid=(1e-6, 1e5)),
        _plant("g", "g", "m/s²", "gravity", None, "puma3", lo_inc=True,
               defaults={"puma3": 9.81, "puma3-model": 10.0}, valid=(0.0, 100.0)),
        # -- the rig's board only ------------------------------------------------------------
        Param("pwm_limit", "rig", "", "PWM", "output clamp |PWM|", 0.0, True, 255.0, True,
              default=255.0, rig_index=17, firmware=True),
        Param("vel_limit", "rig", "", "rad/s", "speed limit (drive outward refused)", 0.0,
              False, 50.0, True, default=12.0, rig_index=18),
        Param("pos_limit", "rig", "", "rad", "position limit (drive outward refused)", 0.0,
              False, 1000.0, True, default=20.0, rig_index=19),
        Param("watchdog_ms", "rig", "", "ms", "heartbeat timeout", 20.0, True, 60000.0, True,
              kind="integer", default=500.0, rig_index=20),
        # -- issue 15: identification experiments (rig) and the sensing path's structure ----
        # Open-loop excitation of the rig (experiments chirp, prbs, steps, ramp, reversals:
        # EXCITATIONS, the
        # generator of hardware/excitation.py and core/excitation.hpp); the duty goes through
        # the rig's limits as the controller's does: clamped to ±pwm_limit, drive outward cut
        # beyond vel_limit or pos_limit, and |q| > pos_limit ends the run (END | POS_LIMIT:
        # the envelope of an open-loop run; set pos_limit to the rig's travel before one).
        # The schema travels in HELLO (≤ 1024 bytes: 993 with these 3 entries). The band
        # [exc_f0, exc_f1]: the chirp's sweep; PRBS bits of round(0.44/(exc_f1·δt)) steps
        # (its −3 dB band up to exc_f1); steps +A, 0, −A, 0 each held 1/(4·exc_f0); ramp a
        # triangle 0 → A → −A → 0 of period 1/exc_f0 (deadband, breakaway); reversals ±A
        # each held 1/(2·exc_f0) (backlash).
        Param("exc_amp", "rig", "", "PWM", "excitation amplitude (open loop)", 0.0, True,
              255.0, True, default=60.0, rig_index=21),
        Param("exc_f0", "rig", "", "Hz", "excitation band: lowest frequency", 0.0, False,
              500.0, True, default=0.2, rig_index=22),
        Param("exc_f1", "rig", "", "Hz", "excitation band: highest frequency", 0.0, False,
              500.0, True, default=8.0, rig_index=23),
        # The encoder sensing's structure (the rig calibration's discrete choices;
        # sims/calibrate.py): the defaults are the model as it was before them, bit for bit.
        Param("iir_order", "sensing", "", "1", "IIR low-pass order (1 or 2 Butterworth)", 1.0,
              True, 2.0, True, kind="integer", default=2.0, parts=("encoder",)),
        Param("delay", "sensing", "", "steps", "encoder transport delay", 0.0, True, 3.0, True,
              kind="integer", default=0.0, parts=("encoder",)),
        # -- issue 12: the weighted sums' kernel (static structure; fpic_jax._kernels) -------
        Param("kernel", "loop", "", "", "weighted-sum kernel (exact ring, soe(K), taps(M))", 0,
              True, len(KERNELS) - 1, True, kind="enum", default=0.0, choices=KERNELS),
        Param("soe_K", "loop", "K", "1", "soe: exponentials (default: from soe_tol)", 4, True,
              4096, True, kind="integer"),
        Param("soe_tol", "loop", "", "1", "soe: kernel error Σ|ΔC_ℓ| that picks K", 0.0, False,
              1.0, False, default=1e-7),
        Param("taps_M", "loop", "M", "steps", "taps: free taps (default: H; ≤ h_max)", 1, True,
              kind="integer"),
    ]
)
