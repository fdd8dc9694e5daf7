"""The plant-model protocol: what a plant other than the incubator provides to every engine.

A :class:`PlantModel` is a frozen record: states, the one switched actuator, the measured and
controlled state, parameters (truth, the twin's estimate and its σ's, each with a name and a
source), the initial states, the clock, the controller band, the sensor, the plant's faults, and
two compiled right-hand sides of dx/dt = f(x, c, θ) (c ∈ {0, 1} the actuator command):

``derivative(x, c, theta, out)``
    crisp f, for the true plant, the Kalman baselines and the linear twin (forward Euler at
    ``solver_step_s``);
``derivative_ureal(xm, xs, c, tm, ts, out_m, out_s)``
    the same f evaluated in the paper's UReal arithmetic (:mod:`twinbench.core.arith`: every
    operation independent, σ by root-sum-square), for the paper-semantics twin (UADT, MDTS).

Both are numba ``cfunc`` objects of the signatures :data:`DERIVATIVE_SIG` and :data:`UREAL_SIG`
(:func:`derivative` and :func:`derivative_ureal` wrap a plain Python function): the engines take
them as first-class function arguments, so each kernel is compiled once for every plant and cached.

**Write the right-hand side once** (recommended): a plain Python function ``rhs(x, c, th)``
returning one expression per state, with ``+ − × /``, unary ``−``, ``abs`` and
:func:`twinbench.system.expr.sqrt`, :func:`~twinbench.system.expr.sign`,
:func:`~twinbench.system.expr.pos` (max(·, 0)), given to :func:`twinbench.system.expr.define`,
which traces it once and generates both functions (and the variance form and the analytic
Jacobians) from that one record, in the form the fast kernel below takes; pass
``derivative=d.derivative, derivative_ureal=d.derivative_ureal, rhs=d``. The tanks
(:mod:`twinbench.system.tanks`) are written so. Each operation on an uncertain value (a state, a
parameter, a result of those) becomes the :mod:`twinbench.core.arith` UReal operation a
hand-written form would use, in the written order, so write it as the paper's reference would
(divisions as products with 1/A: ``1.0 / th[1]`` is ``u_div(1.0, 0.0, tm[1], ts[1])``).

**A hand-written pair** stays accepted. Evaluated with all σ's zero, ``derivative_ureal`` must
return ``derivative``: every :class:`PlantModel` is checked when it is built
(:func:`check_derivatives`, at the initial states and parameters and two perturbed points, both
commands), and a pair that disagrees is refused in one line naming the state.

Fast on the paper-semantics kernel (optional; any plant runs, with the same decisions either
way; a generated pair always takes the fast path). When both functions are module-level
functions of an importable module, the paper codes run
a kernel generated for the plant (:func:`twinbench.engines.model_loop.specialised_kernel`), which
rewrites each function's Python source for the lanes of a block of runs
(:func:`twinbench.engines.model_loop.lane_functions`: ``x[i]`` becomes ``x[i, lane]``) so the loop
over runs vectorises, and evaluates once per run (and per fault's parameter change) the top-level
statements that read only the parameters. The rewrite applies when the arrays are used only by
one subscript each (``x[0]``, never passed on whole, sliced or measured with ``len``) and the
function has no closure, defaults or nested functions; the hoisting takes statements
``name = expr`` or ``a_x, a_u = u_op(...)`` (one of the UReal operations of
:mod:`twinbench.core.arith`) whose names are bound once and whose expressions are ``+ − × /`` of
parameter subscripts, float constants and earlier such names — so write those first (a
generated form puts them first). Calls of functions numba compiles separately, as the builtin
``max``, keep a loop over runs scalar: ``0.0 if 0.0 > h else h`` is ``max(h, 0.0)`` as Python and
numba evaluate it (``twinbench.system.expr._pos``).

The generated kernel also carries the twin's σ's as **variances** inside ``derivative_ureal``
(:func:`twinbench.engines.model_loop.variance_form`): each UReal operation becomes its variance
twin (:func:`twinbench.core.arith.v_add` ...: the square of its σ rule, the same first-order
propagation with the same independence assumption and the same quirks), so only the values'
square roots (√h of :func:`~twinbench.core.arith.u_sqrt`) and one per state in the Euler step
(σ_new = √(σ² + h²σ_f²) + numerical error) remain: 7 of the three-tank's 30 per twin step. It rounds
σ² once per step where the reference (the cfunc kernel, the per-tick numpy loop) rounds σ per
operation, so the fast path agrees with it to ~1e-15 relative in the σ's (and MDTS's fused
values), not bit for bit; the values of UADT's twin and every decision (commands, syncs, alarms)
are the same. It applies when every σ (the second result of a UReal operation, ``xs[i]``,
``ts[i]``) is used only as a σ operand of a UReal operation, as an argument of a compiled helper
that follows the same rules, in a plain rename, or stored by
``os[i] = s`` / ``om[i], os[i] = u_op(...)``; otherwise (``2.0 * s``, a σ in a value position or
passed to another function) the kernel keeps the σ form, bit for bit the reference's numbers.
This is the paper ("UReal") semantics throughout; the ``linear`` semantics (UADT-L, MDTS-L) are
a different propagation and untouched by it.

The controller is the paper's bang-bang rule (:func:`twinbench.core.arith.switch`) on the measured
state x_m with the band [lower, upper]: its state "raising" turns on at x_m ≤ lower (classical) or
P(X_m ≤ lower) ≥ confidence (uncertainty-aware) and off at x_m ≥ upper / P(X_m ≥ upper) ≥
confidence. ``command_raises`` maps it to the actuator: True (heater, pump) — c = raising; False
(a drain valve) — c = not raising, so the valve opens at the upper level and closes at the lower.

Faults (:class:`ParameterFault`, :class:`StuckActuator`) act on the true plant only; the sensor
faults (bias, stuck reading) are the shared ones of :mod:`twinbench.system.faults`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import cfunc, types

from twinbench.core import limits
from twinbench.core.errors import TwinbenchError, require_finite, require_non_negative, require_positive
from twinbench.system.sensors import AveragedSensor

DERIVATIVE_SIG = types.void(types.float64[::1], types.float64, types.float64[::1], types.float64[::1])
"""``f(x, c, theta, out)``: x (n_x,), command c (0.0 / 1.0), parameters (n_θ,), writes dx/dt (n_x,)."""
UREAL_SIG = types.void(
    types.float64[::1],
    types.float64[::1],
    types.float64,
    types.float64[::1],
    types.float64[::1],
    types.float64[::1],
    types.float64[::1],
)
"""``f(xm, xs, c, tm, ts, out_m, out_s)``: the derivative in UReal arithmetic (means and σ's)."""
JACOBIAN_SIG = types.void(
    types.float64[::1],
    types.float64,
    types.float64[::1],
    types.float64[::1],
    types.float64[:, ::1],
    types.float64[:, ::1],
)
"""``fj(x, c, theta, out, jx, jth)``: f into out (n_x,), ∂f/∂x into jx (n_x, n_x), ∂f/∂θ into jth (n_x, n_θ)."""
DERIVATIVE_TYPE = types.FunctionType(DERIVATIVE_SIG)
UREAL_TYPE = types.FunctionType(UREAL_SIG)


def derivative(py: Callable[..., None]) -> object:
    """A crisp right-hand side compiled as a cached ``cfunc`` of :data:`DERIVATIVE_SIG`."""
    return cfunc(DERIVATIVE_SIG, cache=True, error_model="numpy")(py)


def derivative_ureal(py: Callable[..., None]) -> object:
    """A UReal right-hand side compiled as a cached ``cfunc`` of :data:`UREAL_SIG`."""
    return cfunc(UREAL_SIG, cache=True, error_model="numpy")(py)


@dataclass(frozen=True)
class ParameterFault:
    """From ``start_s`` on, true parameter ``param`` becomes ``value`` (absolute) or ×``factor``."""

    name: str
    description: str
    param: str
    factor: float | None = None
    value: float | None = None

    def __post_init__(self) -> None:
        if (self.factor is None) == (self.value is None):
            raise TwinbenchError(f"fault {self.name}: give exactly one of factor and value")


@dataclass(frozen=True)
class StuckActuator:
    """From ``start_s`` on, the true actuator stays at ``command`` (0 or 1) whatever is commanded."""

    name: str
    description: str
    command: int
    actuator: str = ""
    """The actuator that sticks (its :class:`Actuator` name; blank: the plant's first)."""

    def __post_init__(self) -> None:
        if self.command not in (0, 1):
            raise TwinbenchError(f"fault {self.name}: command must be 0 or 1, got {self.command!r}")


PlantFault = ParameterFault | StuckActuator


@dataclass(frozen=True)
class Parameter:
    """One model parameter: its truth, the twin's estimate ± σ, its unit and where it comes from,
    and its physical range (``lower`` .. ``upper`` in ``unit``; ``lower_open``: the lower bound
    itself excluded, as for an area > 0). Truth and twin must lie in the range (checked here, so for
    every plant, plug-ins included, and for every override of an experiment file or preset); a
    fault's changed value is checked when a scenario is built (:func:`check_fault_value`)."""

    name: str
    unit: str
    truth: float
    twin: float
    twin_sigma: float
    source: str
    lower: float = -math.inf
    upper: float = math.inf
    lower_open: bool = False

    def __post_init__(self) -> None:
        require_finite(f"parameter {self.name} truth", self.truth)
        require_finite(f"parameter {self.name} twin", self.twin)
        require_non_negative(f"parameter {self.name} twin_sigma", self.twin_sigma)
        if not (self.lower <= self.upper) or math.isnan(self.lower) or math.isnan(self.upper):
            raise TwinbenchError(f"parameter {self.name}: range [{self.lower}, {self.upper}] is empty")
        for label in ("truth", "twin"):
            self.check_value(getattr(self, label), label)

    @property
    def range_text(self) -> str:
        """The range as a message shows it, e.g. ``> 0 m²`` or ``in [0, 10] m``."""
        unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
        low = ("> " if self.lower_open else ">= ") + f"{self.lower:g}"
        if math.isinf(self.upper):
            return f"{low}{unit}"
        if math.isinf(self.lower):
            return f"<= {self.upper:g}{unit}"
        return f"{low} and <= {self.upper:g}{unit}"

    def contains(self, value: float) -> bool:
        """True if ``value`` lies in the parameter's physical range."""
        above = value > self.lower if self.lower_open else value >= self.lower
        return bool(above and value <= self.upper)

    def check_value(self, value: float, label: str) -> float:
        """``value`` if in the range, else a one-line error naming the parameter, ``label`` and the range."""
        if not self.contains(value):
            raise TwinbenchError(
                f"parameter {self.name} {label} = {value!r} is outside its physical range ({self.range_text})"
            )
        return value


@dataclass(frozen=True)
class Output:
    """One measured output y_j = x[state] (state unit), read by the plant's sensor (one averaged
    sensor set per output, all of the plant's :class:`~twinbench.system.sensors.AveragedSensor`)."""

    name: str
    state: int
    """Index of the state the output reads."""


@dataclass(frozen=True)
class Actuator:
    """One switched actuator u_k ∈ {0, 1} with its bang-bang controller on a named output.

    ``command_raises``: True (a pump) — u = the controller's "raising" state; False (a drain valve)
    — u = not raising. The band is [lower, upper] in the output's unit.
    """

    name: str
    output: str
    """Name of the :class:`Output` the controller watches."""
    lower: float
    upper: float
    command_raises: bool = True

    def __post_init__(self) -> None:
        require_finite(f"actuator {self.name} lower", self.lower)
        require_finite(f"actuator {self.name} upper", self.upper)
        if not self.lower < self.upper:
            raise TwinbenchError(f"actuator {self.name}: lower={self.lower} must be below upper={self.upper}")


MAX_ACTUATORS = 16
"""Most switched actuators of one plant: their 0/1 commands travel as the bits of one float
(:meth:`PlantModel.command_code`), exact up to 2⁵³."""


@dataclass(frozen=True)
class PlantModel:
    """A plant for the generic engines (see the module docstring). Lengths: n_x states, n_θ parameters."""

    name: str
    description: str
    """One line (``twinbench list``)."""
    source: str
    """Where the model and its numbers come from."""
    state_names: tuple[str, ...]
    unit: str
    """Unit of the states and of the reading (e.g. "m")."""
    measured: int
    """Index of the measured and controlled state."""
    actuator: str
    """Name of the switched input (e.g. "valve", "pump")."""
    command_raises: bool
    """True: c = 1 raises x_m (heater, pump); False: c = 1 lowers it (drain valve)."""
    parameters: tuple[Parameter, ...]
    truth_x0: tuple[float, ...]
    twin_x0: tuple[float, ...]
    twin_x0_sigma: tuple[float, ...]
    solver_step_s: float
    control_period_s: float
    duration_s: float
    lower: float
    upper: float
    sensor: AveragedSensor
    reliability_limit: float
    """MDTS resets when the twin's σ of x_m exceeds this (state unit)."""
    derivative: object = field(repr=False)
    derivative_ureal: object = field(repr=False)
    faults: tuple[PlantFault, ...] = ()
    fault_time_s: float = 0.0
    """When the plant's faults start in the study (s)."""
    confidence: float = 0.95
    """Confidence c of the uncertainty-aware controller."""
    q_model: tuple[float, ...] = ()
    """Additive process noise of the Kalman baselines per control period (state unit², per state;
    empty: none)."""
    rhs: object = field(default=None, repr=False, compare=False)
    """The single-source definition the two functions were generated from
    (:class:`twinbench.system.expr.RightHandSide`: its analytic Jacobians), or None (a hand-written
    pair; set to None when the functions are not its own, e.g. replaced in a copy)."""
    state_lower: tuple[float, ...] = ()
    """Physical lower bound of each state (state unit; empty: unbounded), e.g. a level ≥ 0."""
    state_upper: tuple[float, ...] = ()
    """Physical upper bound of each state (state unit; empty: unbounded), e.g. the tank's height."""
    outputs: tuple[Output, ...] = ()
    """The measured outputs y = h(x) ∈ ℝ^m (empty: the one output ``measured``). The first is the
    primary output: ``measured`` must be its state."""
    actuators: tuple[Actuator, ...] = ()
    """The switched actuators u ∈ {0, 1}^p, each with its controller band on a named output (empty:
    the one actuator ``actuator`` on ``measured`` with ``lower`` .. ``upper`` and
    ``command_raises``). The first is the primary actuator: its band and sense must be those fields.
    The right-hand side's command argument carries them as bits, c = Σ_k 2^k u_k
    (:meth:`command_code`; :func:`twinbench.system.expr.define` with ``n_u``)."""

    def __post_init__(self) -> None:
        nx = len(self.state_names)
        for label, v in (("truth_x0", self.truth_x0), ("twin_x0", self.twin_x0), ("twin_x0_sigma", self.twin_x0_sigma)):
            if len(v) != nx:
                raise TwinbenchError(f"plant {self.name}: {label} has {len(v)} values for {nx} states")
        self._check_states()
        if self.q_model and len(self.q_model) != nx:
            raise TwinbenchError(f"plant {self.name}: q_model has {len(self.q_model)} values for {nx} states")
        if not 0 <= self.measured < nx:
            raise TwinbenchError(f"plant {self.name}: measured={self.measured} is not a state index")
        for label in ("solver_step_s", "control_period_s", "duration_s", "reliability_limit"):
            require_positive(f"plant {self.name} {label}", getattr(self, label))
        check_clock(self.name, self.solver_step_s, self.control_period_s, self.duration_s)
        if not self.lower < self.upper:
            raise TwinbenchError(f"plant {self.name}: lower={self.lower} must be below upper={self.upper}")
        steps = self.control_period_s / self.solver_step_s
        if abs(steps - round(steps)) > 1e-9 * steps:
            raise TwinbenchError(f"plant {self.name}: control_period_s is not a whole number of solver steps")
        names = [p.name for p in self.parameters]
        for f in self.faults:
            if isinstance(f, ParameterFault) and f.param not in names:
                raise TwinbenchError(f"plant {self.name}: fault {f.name} names unknown parameter {f.param!r}")
            if isinstance(f, StuckActuator) and f.actuator and f.actuator not in [a.name for a in self.actuator_list]:
                raise TwinbenchError(f"plant {self.name}: fault {f.name} names unknown actuator {f.actuator!r}")
        for label, fn in (("derivative", self.derivative), ("derivative_ureal", self.derivative_ureal)):
            if not hasattr(fn, "address"):
                raise TwinbenchError(
                    f"plant {self.name}: {label} must be a numba cfunc (twinbench.system.model.{label})"
                )
        if self.rhs is not None and (
            getattr(self.rhs, "derivative", None) is not self.derivative
            or getattr(self.rhs, "derivative_ureal", None) is not self.derivative_ureal
        ):  # a copy with other functions (dataclasses.replace): the definition is not theirs
            object.__setattr__(self, "rhs", None)
        self._check_channels()
        check_derivatives(self)

    def _check_channels(self) -> None:
        """Outputs: distinct names, state indices; the first reads ``measured``. Actuators: distinct
        names, each on a known output; the first is ``actuator`` with the model's band and sense."""
        outs, acts = self.output_list, self.actuator_list
        names = [o.name for o in outs]
        if len(set(names)) != len(names) or len({o.state for o in outs}) != len(outs):
            raise TwinbenchError(f"plant {self.name}: outputs repeat a name or a state ({', '.join(names)})")
        for o in outs:
            if not 0 <= o.state < self.n_x:
                raise TwinbenchError(f"plant {self.name}: output {o.name} reads state {o.state}, not a state index")
        if outs[0].state != self.measured:
            raise TwinbenchError(f"plant {self.name}: the first output must read measured={self.measured}")
        if not 1 <= len(acts) <= MAX_ACTUATORS or len({a.name for a in acts}) != len(acts):
            raise TwinbenchError(f"plant {self.name}: 1 to {MAX_ACTUATORS} actuators with distinct names")
        for a in acts:
            if a.output not in names:
                raise TwinbenchError(
                    f"plant {self.name}: actuator {a.name} watches unknown output {a.output!r} (known: {', '.join(names)})"
                )
        first = acts[0]
        if (first.name, first.lower, first.upper, first.command_raises) != (
            self.actuator,
            self.lower,
            self.upper,
            self.command_raises,
        ) or first.output != outs[0].name:
            raise TwinbenchError(
                f"plant {self.name}: the first actuator must be {self.actuator} on the first output with "
                "the model's lower, upper and command_raises"
            )

    def _check_states(self) -> None:
        """Initial states finite and inside :attr:`state_lower` .. :attr:`state_upper`, their σ's ≥ 0."""
        nx = len(self.state_names)
        for label, bounds in (("state_lower", self.state_lower), ("state_upper", self.state_upper)):
            if bounds and len(bounds) != nx:
                raise TwinbenchError(f"plant {self.name}: {label} has {len(bounds)} values for {nx} states")
        lo = self.state_lower or (-math.inf,) * nx
        hi = self.state_upper or (math.inf,) * nx
        for i, state in enumerate(self.state_names):
            for label, values in (("truth_x0", self.truth_x0), ("twin_x0", self.twin_x0)):
                v = require_finite(f"plant {self.name}: {label} of {state}", values[i])
                if not lo[i] <= v <= hi[i]:
                    raise TwinbenchError(
                        f"plant {self.name}: {label} of {state} = {v!r} {self.unit} is outside its physical "
                        f"range [{lo[i]:g}, {hi[i]:g}] {self.unit}"
                    )
            require_non_negative(f"plant {self.name}: twin_x0_sigma of {state}", self.twin_x0_sigma[i])

    # --- shapes and arrays --------------------------------------------------------------------

    @property
    def n_x(self) -> int:
        return len(self.state_names)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def truth_params(self) -> np.ndarray:
        return np.array([p.truth for p in self.parameters])

    def twin_params(self) -> np.ndarray:
        return np.array([p.twin for p in self.parameters])

    def twin_sigmas(self) -> np.ndarray:
        return np.array([p.twin_sigma for p in self.parameters])

    @property
    def steps_per_tick(self) -> int:
        return int(round(self.control_period_s / self.solver_step_s))

    @property
    def sigma_reading(self) -> float:
        return float(self.sensor.sigma_c)

    def fault(self, name: str) -> PlantFault:
        """The plant's fault called ``name`` (one-line error naming the known ones)."""
        for f in self.faults:
            if f.name == name:
                return f
        known = ", ".join(f.name for f in self.faults) or "none"
        raise TwinbenchError(f"plant {self.name}: unknown fault {name!r} (known: {known})")

    def command(self, raising: np.ndarray) -> np.ndarray:
        """Actuator command (0/1 float) of the controller state ``raising`` (bool)."""
        return np.where(raising, 1.0, 0.0) if self.command_raises else np.where(raising, 0.0, 1.0)

    # --- outputs and actuators (y ∈ ℝ^m, u ∈ {0, 1}^p) --------------------------------------

    @property
    def output_list(self) -> tuple[Output, ...]:
        """The outputs: :attr:`outputs`, or the one output ``measured``."""
        return self.outputs or (Output(self.state_names[self.measured], self.measured),)

    @property
    def actuator_list(self) -> tuple[Actuator, ...]:
        """The actuators: :attr:`actuators`, or the one actuator of the model's band."""
        return self.actuators or (
            Actuator(self.actuator, self.output_list[0].name, self.lower, self.upper, self.command_raises),
        )

    @property
    def output_states(self) -> tuple[int, ...]:
        """State index of each output."""
        return tuple(o.state for o in self.output_list)

    @property
    def n_outputs(self) -> int:
        return len(self.output_list)

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_list)

    @property
    def single_channel(self) -> bool:
        """True for the m = p = 1 case (one output, one actuator)."""
        return self.n_outputs == 1 and self.n_actuators == 1

    def actuator_output(self, k: int) -> int:
        """Index into :attr:`output_list` of the output actuator ``k``'s controller watches."""
        name = self.actuator_list[k].output
        return next(j for j, o in enumerate(self.output_list) if o.name == name)

    def command_code(self, raising: np.ndarray) -> np.ndarray:
        """The command argument of the right-hand side for controller states ``raising`` (n, p) bool:
        c = Σ_k 2^k u_k with u_k = raising_k (or its negation where the actuator lowers its output);
        for one actuator it is :meth:`command` of ``raising[:, 0]``."""
        r = np.asarray(raising, dtype=bool).reshape(raising.shape[0], -1)
        code = np.zeros(r.shape[0])
        for k, a in enumerate(self.actuator_list):
            u = r[:, k] if a.command_raises else ~r[:, k]
            code += np.where(u, float(2**k), 0.0)
        return code


_CHECKED: dict[tuple[int, int, bytes], tuple[object, object]] = {}
"""Memo of :func:`check_derivatives`: (id, id, sample points) -> the checked functions (held, so
their ids are not reused)."""
CHECK_RTOL = 1e-9
"""Relative tolerance of :func:`check_derivatives` per state (of the larger magnitude; or 1e-14 of
the largest derivative at that point, for a state whose derivative is ~0)."""


def check_points(model: PlantModel) -> tuple[tuple[str, np.ndarray, np.ndarray], ...]:
    """The deterministic sample points of :func:`check_derivatives`: (label, x, θ) — the truth's
    and the twin's initial states and parameters, and two perturbed points (each coordinate moved
    by a few %, a zero parameter set to 10⁻³ so the terms it multiplies are exercised)."""
    xt, xw = np.asarray(model.truth_x0, dtype=float), np.asarray(model.twin_x0, dtype=float)
    tt, tw = model.truth_params(), model.twin_params()
    ix, it = np.arange(1, model.n_x + 1), np.arange(1, len(tt) + 1)
    t_up = np.where(tw != 0.0, tw * (1.0 + 0.02 * it), 1e-3)
    t_down = np.where(tt != 0.0, tt * (1.0 - 0.01 * it), 1e-3)
    return (
        ("truth", xt, tt),
        ("twin", xw, tw),
        ("perturbed", xw * (1.0 + 0.05 * ix), t_up),
        ("perturbed", xt * (1.0 - 0.03 * ix), t_down),
    )


def check_derivatives(model: PlantModel) -> None:
    """Refuse a plant whose ``derivative_ureal`` with every σ zero is not its ``derivative``.

    The two right-hand sides are one model written twice (the module docstring); this evaluates
    both at :func:`check_points` with commands 0 and 1 (one compiled call,
    :func:`twinbench.system.model_kernels.sigma_zero_rows`) and compares every state to :data:`CHECK_RTOL` (NaN on both sides agrees).
    A disagreement is a one-line :class:`~twinbench.core.errors.TwinbenchError` naming the plant,
    the state, the command and both values. Run by :class:`PlantModel` when it is built, once per
    pair of functions and sample points.
    """
    from twinbench.system import model_kernels

    points = check_points(model)
    codes = tuple(float(c) for c in range(2 ** min(model.n_actuators, 4)))  # every command of ≤ 4 actuators
    rows = [(label, x, th, c) for label, x, th in points for c in codes]
    xs = np.array([r[1] for r in rows], dtype=float)
    ths = np.array([r[2] for r in rows], dtype=float).reshape(len(rows), len(model.parameters))
    cs = np.array([r[3] for r in rows], dtype=float)
    memo = (id(model.derivative), id(model.derivative_ureal), xs.tobytes() + ths.tobytes())
    if memo in _CHECKED:
        return
    crisp, mean = model_kernels.sigma_zero_rows(model.derivative, model.derivative_ureal, xs, cs, ths)
    with np.errstate(invalid="ignore"):
        scale = np.nanmax(np.abs(crisp), axis=1, initial=0.0)
    for r, (label, _x, _th, c) in enumerate(rows):
        for j, name in enumerate(model.state_names):
            a, b = float(crisp[r, j]), float(mean[r, j])
            if (np.isnan(a) and np.isnan(b)) or a == b:
                continue
            if abs(a - b) <= CHECK_RTOL * max(abs(a), abs(b)) or abs(a - b) <= 1e-14 * scale[r]:
                continue
            raise TwinbenchError(
                f"plant {model.name}: derivative_ureal disagrees with derivative at σ = 0 for state {name} "
                f"(command {int(c)}, {label} point): {b:.6g} (derivative_ureal) vs {a:.6g} (derivative)"
            )
    _CHECKED[memo] = (model.derivative, model.derivative_ureal)


def check_clock(plant: str, solver_step_s: float, control_period_s: float, duration_s: float) -> None:
    """Duration and step limits of every plant: all finite and > 0, at least one control period long
    (a shorter run has no switch and no table row), a solver step no longer than the control period
    and within :data:`twinbench.core.limits.MAX_STEPS_PER_TICK` steps per period; one-line errors."""
    for label, v in (
        ("solver_step_s", solver_step_s),
        ("control_period_s", control_period_s),
        ("duration_s", duration_s),
    ):
        require_positive(f"plant {plant}: {label}", v)
    if solver_step_s > control_period_s:
        raise TwinbenchError(
            f"plant {plant}: solver_step_s={solver_step_s:g} is longer than the control period ({control_period_s:g} s)"
        )
    if duration_s < control_period_s:
        raise TwinbenchError(
            f"plant {plant}: duration_s={duration_s:g} is shorter than one control period ({control_period_s:g} s)"
        )
    limits.check_steps_per_tick(control_period_s, solver_step_s)


def check_fault_value(model: PlantModel, fault: PlantFault) -> None:
    """A :class:`ParameterFault`'s changed true value must stay in the parameter's physical range."""
    if not isinstance(fault, ParameterFault):
        return
    p = next(q for q in model.parameters if q.name == fault.param)
    value = p.truth * fault.factor if fault.factor is not None else fault.value
    assert value is not None
    require_finite(f"plant {model.name}: fault {fault.name} value of {p.name}", value)
    p.check_value(float(value), f"under fault {fault.name}")


def reference_solution(
    model: PlantModel, x0: np.ndarray, theta: np.ndarray, commands: np.ndarray, rtol: float = 1e-10, atol: float = 1e-12
) -> np.ndarray:
    """The true plant by an adaptive solver (scipy ``solve_ivp``, DOP853), command held per tick.

    ``commands`` (n_ticks,) is the command over each control period; returns the state at the end
    of each period, (n_ticks, n_x). The reference against which forward Euler is checked.
    """
    from scipy.integrate import solve_ivp

    from twinbench.system import model_kernels

    x = np.array(x0, dtype=float)
    out = np.empty((len(commands), model.n_x))
    th = np.ascontiguousarray(theta, dtype=float)
    for k, c in enumerate(commands):

        def fun(_t: float, y: np.ndarray, c: float = float(c)) -> np.ndarray:
            return model_kernels.rhs_batch(model, y[None, :], np.array([c]), th[None, :])[0]

        sol = solve_ivp(fun, (0.0, model.control_period_s), x, method="DOP853", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
        out[k] = x
    return out
