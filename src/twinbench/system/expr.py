"""A plant's right-hand side written once: a tiny tracer and the forms every engine takes from it.

A plant author writes dx/dt = f(x, c, θ) once, as an ordinary Python function of ``x`` (states),
``c`` (the actuator command) and ``th`` (parameters) with ``+ − × /``, unary ``−``, ``abs`` and
the primitives :func:`sqrt`, :func:`sign` (of the value) and :func:`pos` (max(·, 0) of the
value), returning one expression per state::

    def rhs(x, c, th):
        inv_a = 1.0 / th[1]
        return [th[0] * inv_a - (1.0 / th[2]) * 9.81 * x[0] * c]

    WATER = define("water_tank", rhs, n_x=1, n_theta=4)

:func:`define` calls it once with traced values, which record each operation in the order written
(:class:`Trace`), and derives from that one record:

* the crisp ``derivative(x, c, th, out)``;
* the paper's UReal ``derivative_ureal(xm, xs, c, tm, ts, om, os)``: each operation on an
  uncertain operand is the :mod:`twinbench.core.arith` UReal operation a hand-written form would
  use, in the written order — node ± node :func:`~twinbench.core.arith.u_add` /
  :func:`~twinbench.core.arith.u_sub`, node × node :func:`~twinbench.core.arith.u_mul`, node ×
  crisp (a constant, the command, a sign) :func:`~twinbench.core.arith.u_scale`, any division
  :func:`~twinbench.core.arith.u_div` with σ = 0 for a crisp operand (so ``1.0 / th[1]`` is
  ``u_div(1.0, 0.0, tm[1], ts[1])``, its quirks included), node ± crisp ``u_add(a, σa, k, 0.0)``,
  −node ``u_scale(a, σa, −1.0)``, √ :func:`~twinbench.core.arith.u_sqrt`, ``abs``
  :func:`~twinbench.core.arith.u_abs`; :func:`pos` clamps the value and keeps the σ, :func:`sign`
  is crisp. States and parameters are uncertain (σ = ``xs[i]``, ``ts[i]``), the command and
  constants crisp. With every σ zero it computes the crisp function's operations: the same bits;
* the variance form ``(xm, xs, c, tm, ts, om, os)`` with the :mod:`twinbench.core.arith` v-ops
  (σ's in, σ²'s out to ``os``), what :func:`twinbench.engines.model_loop.variance_form` makes of
  the UReal form;
* the analytic Jacobians ∂f/∂x, ∂f/∂θ (:meth:`RightHandSide.jacobians`, forward-mode over the
  record; sign′ = 0, pos′ = step) and the one-tick Euler map's (:func:`euler_jacobians`).

The forms are printed as Python source in the plain style the fast paper kernel rewrites
(:func:`twinbench.engines.model_loop.lane_functions`: parameter-only statements first, hoisted;
only UReal operations and renames, so ``variance_form`` takes it), written to the user cache
(:mod:`twinbench.core.generated`: numba caches them, ``inspect.getsource`` reads them) and
compiled with :func:`twinbench.system.model.derivative` / ``derivative_ureal``. Nothing here
rewrites user code: it traces and prints.
"""

from __future__ import annotations

import math
import types as pytypes
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import cfunc, njit

from twinbench.core.errors import TwinbenchError
from twinbench.core.generated import load_generated


@njit(cache=True, inline="always", error_model="numpy")
def _sign(d: float) -> float:
    """sgn(d): 1, −1 or 0 (NaN: 0)."""
    return 1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def _bit(c: float, k: int) -> float:
    """Actuator k's 0/1 command: bit k of the command code c = Σ_k 2^k u_k."""
    return float((int(c) >> k) & 1)


@njit(cache=True, inline="always", error_model="numpy")
def _pos(h: float) -> float:
    """max(h, 0.0), as Python and numba evaluate it (h unless 0 > h: NaN and −0.0 stay), written
    as a compare so it inlines into a loop over runs (numba's ``max`` is a call LLVM's loop
    vectoriser sees before it is inlined, which kept such loops scalar)."""
    return 0.0 if 0.0 > h else h


_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/"}
_CRISP_CALL = {"sqrt": "math.sqrt", "abs": "abs", "sign": "_sign", "pos": "_pos"}


def _operator(op: str, reflected: bool = False) -> Callable[[Expr, object], Expr]:
    """The method ``a <op> b`` (``b <op> a`` if ``reflected``) of :class:`Expr`."""

    def method(self: Expr, other: object) -> Expr:
        return self._bin(op, other, reflected)

    return method


class Expr:
    """One traced value: a leaf (``x``, ``th`` with an index; ``c``; ``const`` with a value) or an
    operation (``add sub mul div neg sqrt abs sign pos``) on earlier ones, appended to its tape."""

    __slots__ = ("args", "crisp", "index", "op", "tape", "value")

    def __init__(self, tape: list[Expr], op: str, args: tuple[Expr, ...] = (), index: int = -1, value: float = 0.0):
        self.tape, self.op, self.args, self.index, self.value = tape, op, args, index, value
        self.crisp: bool = op in ("c", "u", "const", "sign") or (bool(args) and all(a.crisp for a in args))
        """True: no σ (the command, a constant, a sign, or operations of those only)."""
        tape.append(self)

    def _lift(self, other: object) -> Expr:
        if isinstance(other, Expr):
            return other
        if isinstance(other, (int, float)) and not isinstance(other, bool) and math.isfinite(other):
            return Expr(self.tape, "const", value=float(other))
        raise TwinbenchError(f"right-hand side: {other!r} is not a finite number or traced value")

    def _bin(self, op: str, other: object, reflected: bool = False) -> Expr:
        o = self._lift(other)
        return Expr(self.tape, op, (o, self) if reflected else (self, o))

    __add__, __radd__ = _operator("add"), _operator("add", True)
    __sub__, __rsub__ = _operator("sub"), _operator("sub", True)
    __mul__, __rmul__ = _operator("mul"), _operator("mul", True)
    __truediv__, __rtruediv__ = _operator("div"), _operator("div", True)

    def __neg__(self) -> Expr:
        return Expr(self.tape, "neg", (self,))

    def __abs__(self) -> Expr:
        return Expr(self.tape, "abs", (self,))

    def __bool__(self) -> bool:
        raise TwinbenchError("right-hand side: a traced value has no truth value (no if or comparison: use sign, pos)")

    def _compare(self, other: object) -> bool:
        return self.__bool__()

    __lt__ = __le__ = __gt__ = __ge__ = _compare


def _unary(op: str, v: Expr | float, crisp: Callable[[float], float]) -> Expr | float:
    return Expr(v.tape, op, (v,)) if isinstance(v, Expr) else crisp(float(v))


def sqrt(v: Expr | float) -> Expr | float:
    """√v (UReal: :func:`~twinbench.core.arith.u_sqrt`)."""
    return _unary("sqrt", v, math.sqrt)


def sign(v: Expr | float) -> Expr | float:
    """sgn of the value, crisp (its derivative is 0)."""
    return _unary("sign", v, _sign.py_func)


def pos(v: Expr | float) -> Expr | float:
    """max(v, 0) of the value, the σ kept (its derivative is the step 1[v > 0])."""
    return _unary("pos", v, _pos.py_func)


class _Leaves:
    """``x`` or ``th`` while tracing: ``a[i]`` is the i-th leaf (one node per index)."""

    def __init__(self, tape: list[Expr], op: str, n: int) -> None:
        self._nodes = [Expr(tape, op, index=i) for i in range(n)]

    def __getitem__(self, i: int) -> Expr:
        if not isinstance(i, int) or not 0 <= i < len(self._nodes):
            raise TwinbenchError(f"right-hand side: index {i!r} out of range 0..{len(self._nodes) - 1}")
        return self._nodes[i]

    def __len__(self) -> int:
        return len(self._nodes)


@dataclass(frozen=True)
class Trace:
    """The operations reachable from the outputs, parameter-only ones first, else as written."""

    nodes: tuple[Expr, ...]
    outputs: tuple[Expr, ...]
    n_x: int
    n_theta: int


def trace(rhs: Callable[..., Sequence[object]], n_x: int, n_theta: int, n_u: int = 1) -> Trace:
    """Call ``rhs(x, c, th)`` once with traced values and record what it computes; with ``n_u`` > 1
    actuators ``c`` is a sequence of their 0/1 commands u_k (bit k of the command code)."""
    tape: list[Expr] = []
    x, th = _Leaves(tape, "x", n_x), _Leaves(tape, "th", n_theta)
    c: Expr = Expr(tape, "c")
    result = list(rhs(x, c if n_u == 1 else _Leaves(tape, "u", n_u), th))
    if len(result) != n_x:
        raise TwinbenchError(f"right-hand side: {len(result)} derivatives for {n_x} states")
    outs = tuple(c._lift(r) for r in result)
    seen = {id(o) for o in outs}
    for n in reversed(tape):  # the tape is in the order computed: operands before results
        if id(n) in seen:
            seen.update(id(a) for a in n.args)
    ops = [n for n in tape if id(n) in seen and n.args]
    fixed = {id(n) for n in tape if n.op in ("th", "const")}
    for n in ops:
        if all(id(a) in fixed for a in n.args):
            fixed.add(id(n))
    nodes = [n for n in ops if id(n) in fixed] + [n for n in ops if id(n) not in fixed]
    return Trace(tuple(nodes), outs, n_x, n_theta)


# --- printing -------------------------------------------------------------------------------------


def _emit(t: Trace, form: str) -> list[str]:
    """The body of the ``crisp``, ``ureal`` or ``variance`` function of ``t``: one line per operation."""
    pre = {"ureal": "u_", "variance": "v_"}.get(form, "")
    leaf = {"crisp": ("x", "th", None, None), "ureal": ("xm", "tm", "xs", "ts"), "variance": ("xm", "tm", "xs", "ts")}
    xa, ta, xsa, tsa = leaf[form]
    ref: dict[int, tuple[str, str | None]] = {}  # node -> (value, σ or None: crisp)

    def get(n: Expr) -> tuple[str, str | None]:
        if n.op == "const":
            return repr(n.value), None
        if n.op == "c":
            return "c", None
        if n.op == "u":
            return f"_bit(c, {n.index})", None
        if n.op in ("x", "th"):
            v, s = (xa, xsa) if n.op == "x" else (ta, tsa)
            if s is None:
                return f"{v}[{n.index}]", None
            return f"{v}[{n.index}]", (f"{s}[{n.index}] * {s}[{n.index}]" if form == "variance" else f"{s}[{n.index}]")
        return ref[id(n)]

    def sigma(s: str | None) -> str:
        return "0.0" if s is None else s

    uses = Counter(id(a) for n in t.nodes for a in n.args) + Counter(id(o) for o in t.outputs)
    direct = {id(o): j for j, o in enumerate(t.outputs) if o.args and uses[id(o)] == 1 and o.op != "pos"}
    lines: list[str] = []
    for k, n in enumerate(t.nodes):
        name = f"v{k}"
        args = [get(a) for a in n.args]
        if form == "crisp" or n.crisp:
            vals = [a[0] for a in args]
            expr = f"{vals[0]} {_BINARY[n.op]} {vals[1]}" if n.op in _BINARY else ""
            expr = expr or (f"-{vals[0]}" if n.op == "neg" else f"{_CRISP_CALL[n.op]}({vals[0]})")
            j = direct.get(id(n))
            if j is None:
                lines.append(f"{name} = {expr}")
                ref[id(n)] = (name, None)
            else:
                lines += [f"out[{j}] = {expr}"] if form == "crisp" else [f"om[{j}] = {expr}", f"os[{j}] = 0.0"]
            continue
        if n.op == "pos":
            lines.append(f"{name}_x = _pos({args[0][0]})")
            ref[id(n)] = (f"{name}_x", args[0][1])
            continue
        (ax, au), (bx, bu) = args[0], args[-1]
        if n.op in ("neg", "sqrt", "abs"):
            call = f"{pre}scale({ax}, {au}, -1.0)" if n.op == "neg" else f"{pre}{n.op}({ax}, {au})"
        elif n.op == "mul" and (au is None or bu is None):
            (ux, uu), k_ = ((bx, bu), ax) if au is None else ((ax, au), bx)
            call = f"{pre}scale({ux}, {uu}, {k_})"
        else:
            call = f"{pre}{n.op}({ax}, {sigma(au)}, {bx}, {sigma(bu)})"
        target = f"om[{direct[id(n)]}], os[{direct[id(n)]}]" if id(n) in direct else f"{name}_x, {name}_u"
        lines.append(f"{target} = {call}")
        ref[id(n)] = (f"{name}_x", f"{name}_u")
    for j, o in enumerate(t.outputs):
        if id(o) in direct:
            continue
        v, s = get(o)
        lines += [f"out[{j}] = {v}"] if form == "crisp" else [f"om[{j}] = {v}", f"os[{j}] = {sigma(s)}"]
    return lines


def _emit_jacobian(t: Trace) -> list[str]:
    """The body of ``<name>_fj(x, c, th, out, jx, jth)``: f (the crisp form's operations, in its
    order, so the same bits) into ``out`` and, in forward mode over the trace, ∂f/∂x into ``jx``
    (n_x, n_x) and ∂f/∂θ into ``jth`` (n_x, n_θ); only structurally non-zero partials are computed
    (sign′ = 0, pos′ = 1[v > 0], |v|′ = sgn v, as :meth:`RightHandSide.jacobians`)."""
    nx = t.n_x
    val: dict[int, str] = {}
    grad: dict[int, dict[int, str]] = {}
    lines: list[str] = []

    def get(n: Expr) -> tuple[str, dict[int, str]]:
        if n.op == "const":
            return repr(n.value), {}
        if n.op == "c":
            return "c", {}
        if n.op == "u":
            return f"_bit(c, {n.index})", {}
        if n.op == "x":
            return f"x[{n.index}]", {n.index: "1.0"}
        if n.op == "th":
            return f"th[{n.index}]", {nx + n.index: "1.0"}
        return val[id(n)], grad[id(n)]

    for k, n in enumerate(t.nodes):
        (a, ga), (b, gb) = get(n.args[0]), get(n.args[-1])
        name = f"v{k}"
        if n.op in _BINARY:
            lines.append(f"{name} = {a} {_BINARY[n.op]} {b}")
        elif n.op == "neg":
            lines.append(f"{name} = -{a}")
        else:
            lines.append(f"{name} = {_CRISP_CALL[n.op]}({a})")
        g: dict[int, str] = {}
        for i in sorted(set(ga) | set(gb)):
            da, db = ga.get(i), gb.get(i)
            if n.op == "add":
                e = f"{da} + {db}" if da and db else (da or db)
            elif n.op == "sub":
                e = f"{da} - {db}" if da and db else (da or f"-{db}")
            elif n.op == "mul":
                e = " + ".join(x for x in ((f"{da} * {b}" if da else ""), (f"{a} * {db}" if db else "")) if x)
            elif n.op == "div":
                e = f"({da or '0.0'} - {name} * {db}) / {b}" if db else f"{da} / {b}"
            elif n.op == "neg":
                e = f"-{da}"
            elif n.op == "sqrt":  # a zero partial stays zero at √0 (an exactly constant operand)
                e = f"({da} / (2.0 * {name}) if {da} != 0.0 else 0.0)"
            elif n.op == "abs":
                e = f"_sign({a}) * {da}"
            elif n.op == "pos":
                e = f"({da} if {a} > 0.0 else 0.0)"
            else:  # sign: zero derivative
                continue
            lines.append(f"g{k}_{i} = {e}")
            g[i] = f"g{k}_{i}"
        val[id(n)], grad[id(n)] = name, g
    for j, o in enumerate(t.outputs):
        v, g = get(o)
        lines.append(f"out[{j}] = {v}")
        for i in range(nx + t.n_theta):
            target = f"jx[{j}, {i}]" if i < nx else f"jth[{j}, {i - nx}]"
            lines.append(f"{target} = {g.get(i, '0.0')}")
    return lines


_HEADER = '''"""Generated by twinbench.system.expr from the right-hand side {name} (key {{key}}); do not edit."""

import math

from twinbench.core.arith import u_abs, u_add, u_div, u_mul, u_scale, u_sqrt, u_sub
from twinbench.core.arith import v_abs, v_add, v_div, v_mul, v_scale, v_sqrt, v_sub
from twinbench.system.expr import _bit, _pos, _sign
'''


def source(t: Trace, name: str) -> str:
    """The module text: ``<name>_f`` (crisp), ``<name>_fu`` (UReal), ``<name>_fv`` (variances),
    ``<name>_fj`` (f and its Jacobians, :data:`twinbench.system.model.JACOBIAN_SIG`)."""
    parts = [_HEADER.format(name=name)]
    for suffix, params, form in (
        ("f", "x, c, th, out", "crisp"),
        ("fu", "xm, xs, c, tm, ts, om, os", "ureal"),
        ("fv", "xm, xs, c, tm, ts, om, os", "variance"),
    ):
        body = "".join(f"    {line}\n" for line in _emit(t, form))
        parts.append(f"\ndef {name}_{suffix}({params}):\n{body}")
    body = "".join(f"    {line}\n" for line in _emit_jacobian(t))
    parts.append(f"\ndef {name}_fj(x, c, th, out, jx, jth):\n{body}")
    return "\n".join(parts)


# --- the definition -------------------------------------------------------------------------------


@dataclass(frozen=True)
class RightHandSide:
    """A plant's right-hand side defined once (:func:`define`) and the forms derived from it."""

    name: str
    trace: Trace = field(repr=False)
    text: str = field(repr=False)
    """The generated module's source."""
    derivative: object = field(repr=False)
    """Crisp cfunc of :data:`twinbench.system.model.DERIVATIVE_SIG`."""
    derivative_ureal: object = field(repr=False)
    """UReal cfunc of :data:`twinbench.system.model.UREAL_SIG`."""
    variance: Callable[..., None] = field(repr=False)
    """Plain Python ``(xm, xs, c, tm, ts, om, os)``: σ's in, σ²'s out (njit it to run fast)."""
    jacobian: object = field(default=None, repr=False)
    """cfunc ``(x, c, th, out, jx, jth)`` of :data:`twinbench.system.model.JACOBIAN_SIG`: f, ∂f/∂x and
    ∂f/∂θ at one point (the analytic Jacobians the EKF and the linear twins use)."""

    def jacobians(self, x: np.ndarray, c: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, ∂f/∂x, ∂f/∂θ) at every row: x (m, n_x), c (m,), θ (m, n_θ) -> (m, n_x),
        (m, n_x, n_x), (m, n_x, n_θ). Forward mode over the trace in numpy (sign′ = 0,
        pos′ = 1[v > 0], |v|′ = sgn v)."""
        x, th = np.atleast_2d(np.asarray(x, dtype=float)), np.atleast_2d(np.asarray(theta, dtype=float))
        c = np.broadcast_to(np.asarray(c, dtype=float), (x.shape[0],))
        t, m = self.trace, x.shape[0]
        nz = t.n_x + t.n_theta
        val: dict[int, tuple[np.ndarray, np.ndarray]] = {}

        def get(n: Expr) -> tuple[np.ndarray, np.ndarray]:
            if n.op in ("x", "th"):
                j = n.index if n.op == "x" else t.n_x + n.index
                g = np.zeros((m, nz))
                g[:, j] = 1.0
                return (x[:, n.index] if n.op == "x" else th[:, n.index]), g
            if n.op in ("c", "const"):
                return (c if n.op == "c" else np.full(m, n.value)), np.zeros((m, nz))
            if n.op == "u":
                return ((c.astype(np.int64) >> n.index) & 1).astype(float), np.zeros((m, nz))
            return val[id(n)]

        with np.errstate(divide="ignore", invalid="ignore"):
            for n in t.nodes:
                (a, ga), (b, gb) = get(n.args[0]), get(n.args[-1])
                if n.op == "add":
                    r, g = a + b, ga + gb
                elif n.op == "sub":
                    r, g = a - b, ga - gb
                elif n.op == "mul":
                    r, g = a * b, ga * b[:, None] + a[:, None] * gb
                elif n.op == "div":
                    r = a / b
                    g = (ga - r[:, None] * gb) / b[:, None]
                elif n.op == "neg":
                    r, g = -a, -ga
                elif n.op == "sqrt":
                    r = np.sqrt(a)
                    g = np.where(ga == 0.0, 0.0, ga / (2.0 * r[:, None]))
                elif n.op == "abs":
                    r, g = np.abs(a), np.sign(a)[:, None] * ga
                elif n.op == "sign":
                    r, g = np.sign(a), np.zeros_like(ga)
                else:  # pos
                    r, g = np.where(0.0 > a, 0.0, a), np.where((a > 0.0)[:, None], ga, 0.0)
                val[id(n)] = (r, g)
            outs = [get(o) for o in t.outputs]
        f = np.stack([np.broadcast_to(v, (m,)) for v, _ in outs], axis=1)
        jac = np.stack([g for _, g in outs], axis=1)
        return f, jac[:, :, : t.n_x], jac[:, :, t.n_x :]


def _compile(text: str, name: str) -> pytypes.ModuleType:
    """Import the generated module (cached cfuncs); if it cannot be written, run it from memory
    (uncached cfuncs; the fast paper kernel then falls back to calling them through pointers)."""
    from twinbench.system.model import DERIVATIVE_SIG, JACOBIAN_SIG, UREAL_SIG

    module = load_generated("plant", text, ())
    cache = module is not None
    if module is None:
        module = pytypes.ModuleType(f"twinbench_plant_{name}")
        exec(compile(text.replace("{key}", "in memory"), f"<plant {name}>", "exec"), module.__dict__)
    for suffix, sig in (("f", DERIVATIVE_SIG), ("fu", UREAL_SIG), ("fj", JACOBIAN_SIG)):
        py = getattr(module, f"{name}_{suffix}")
        setattr(module, f"{name}_{suffix}", cfunc(sig, cache=cache, error_model="numpy")(py))
    return module


def define(name: str, rhs: Callable[..., Sequence[object]], n_x: int, n_theta: int, n_u: int = 1) -> RightHandSide:
    """Trace ``rhs(x, c, th)`` (see the module docstring) and compile its forms; ``name`` (a Python
    identifier) names the generated functions ``<name>_f``, ``<name>_fu``, ``<name>_fv``. With
    ``n_u`` > 1 switched actuators, ``c`` is the sequence u_0 .. u_{p-1} of their 0/1 commands, each
    the bit of the command code c = Σ_k 2^k u_k the engines pass (:meth:`PlantModel.command_code`)."""
    if not name.isidentifier():
        raise TwinbenchError(f"right-hand side: name {name!r} is not a Python identifier")
    if not isinstance(n_u, int) or n_u < 1:
        raise TwinbenchError(f"right-hand side {name}: n_u must be a whole number >= 1, got {n_u!r}")
    t = trace(rhs, n_x, n_theta, n_u)
    text = source(t, name)
    module = _compile(text, name)
    return RightHandSide(
        name,
        t,
        text,
        getattr(module, f"{name}_f"),
        getattr(module, f"{name}_fu"),
        getattr(module, f"{name}_fv"),
        getattr(module, f"{name}_fj"),
    )


def euler_jacobians(
    rhs: RightHandSide, x: np.ndarray, c: np.ndarray, theta: np.ndarray, n_steps: int, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, F, G) of ``n_steps`` forward-Euler steps x ← x + h f(x, c, θ) at every row (numpy
    reference): Φ (m, n_x), F = ∂Φ/∂x = Π (I + h ∂f/∂x) (m, n_x, n_x), G = ∂Φ/∂θ (m, n_x, n_θ) by
    the chain rule G ← (I + h ∂f/∂x) G + h ∂f/∂θ, every factor at the step's own state."""
    xk = np.array(np.atleast_2d(x), dtype=float)
    m, nx = xk.shape
    th = np.atleast_2d(np.asarray(theta, dtype=float))
    big_f = np.tile(np.eye(nx), (m, 1, 1))
    big_g = np.zeros((m, nx, th.shape[1]))
    for _ in range(n_steps):
        f, a, b = rhs.jacobians(xk, c, th)
        step = np.eye(nx) + h * a
        big_f, big_g = step @ big_f, step @ big_g + h * b
        xk = xk + h * f
    return xk, big_f, big_g
