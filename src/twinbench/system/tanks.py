"""Two more plants through the plant-model protocol (:mod:`twinbench.system.model`).

``water-tank`` — the INTO-CPS single water tank
    Source: INTO-CPS-Association/example-single_watertank, the OpenModelica port of its 20-sim
    tank (package ``WaterTank``, model ``SingleWaterTank``: area 1 m², gravity 9.81, density 1,
    inflow ``fs_phi`` 1.0, drain resistance ``drain_r`` 9; ``der(volume) = fs_phi −
    valve · g ρ volume / drain_r``), and the controller thresholds of its multi-model
    ``Multi-models/mm-OM/.../mm.json`` (``minlevel`` 1, ``maxlevel`` 2: the valve opens at the
    upper level and closes below the lower one). With h = volume / area::

        dh/dt = q_in / A − c · (g ρ / r) · h − k_leak · h                                 (W1)

    linear in h (so its Kalman filter is exact); c = 1 is the open drain valve (it *lowers* the
    level: ``command_raises=False``). k_leak (1/s, 0 nominal) is the leak fault's parameter.

``three-tank`` — three cylindrical tanks in series with Torricelli outflows (DTS200-type)
    The classic fault-diagnosis benchmark (Amira DTS200 laboratory plant). Tank 1 is filled by a
    switched pump; water flows 1 → 2 → 3 → out through pipes of cross-section S_n::

        q_ij  = a_ij S_n sgn(h_i − h_j) √(2 g |h_i − h_j|),   q_3 = a_3 S_n √(2 g h_3)
        q_L   = k_L S_n √(2 g h_1)                                   (leak of tank 1, 0 nominal)
        A dh_1/dt = c Q_p − q_12 − q_L,  A dh_2/dt = q_12 − q_23,  A dh_3/dt = q_23 − q_3      (T1)

    A = 0.0154 m², S_n = 5·10⁻⁵ m², Q_p = 10⁻⁴ m³/s: the DTS200's values as quoted throughout the
    fault-diagnosis literature (e.g. Theilliol, Noura & Ponsart 2002, ISA Transactions 41(3)); the
    outflow coefficients a_ij differ between papers and set-ups; 0.5, 0.5 and 0.6 here are a
    choice in the quoted range. The DTS200 measures all three levels and has two pumps; this
    plant keeps one pump and measures (and controls) h_1 only — the protocol's single measured
    output — so h_2 and h_3 are hidden states, like the incubator's heater temperature. The band
    0.40–0.50 m keeps h_1 under the 0.62 m tank height.

``dts200`` — the DTS200 three-tank with its two pumps and three level sensors
    The same tanks and pipes as ``three-tank`` (same values), as the laboratory plant is run in
    the fault-diagnosis literature: pump 1 fills tank 1 and pump 2 tank 3, all three levels are
    measured, and h1 and h3 are each kept in a band by their own pump's bang-bang controller
    (0.40–0.50 m and 0.20–0.30 m, a choice)::

        A dh_1/dt = u_1 Q_1 − q_12 − q_L,  A dh_2/dt = q_12 − q_23,  A dh_3/dt = u_2 Q_2 + q_23 − q_3   (D1)

    Q_2 = 10⁻⁴ m³/s as Q_1 (the DTS200's pumps are alike). u = (u_1, u_2) are bits 0 and 1 of the
    command code (:meth:`twinbench.system.model.PlantModel.command_code`).

Choices, not data, as for the incubator (:func:`twinbench.system.plants.incubator`): the twin's
parameter estimates (off the truth by about one σ, like the paper's twin), their σ's, the
initial-state σ's, the sensors (two averaged level sensors with uniform error), the reliability
limits (≈ 1.5 σ_reading, the paper's 0.3 °C against its 0.204 °C reading), control periods and
run lengths, the faults' sizes and the Kalman baselines' additive process noise.

Each right-hand side is written once (:mod:`twinbench.system.expr`), its crisp and UReal forms
generated from it: the UReal form applies each operation's :mod:`twinbench.core.arith` UReal rule
in the written order, so with σ = 0 the two agree bit for bit. Divisions are written as products
with 1/A and 1/r, as the paper's reference writes the incubator (1/C), which keeps away from
UReal's general-division quirk (:func:`twinbench.core.arith.u_div`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from twinbench.system.expr import Expr, define, pos, sign, sqrt
from twinbench.system.model import Actuator, Output, Parameter, ParameterFault, PlantModel, StuckActuator
from twinbench.system.sensors import AveragedSensor

G_M_S2 = 9.81
"""Gravity (m/s²), as in the INTO-CPS model; crisp."""
RHO = 1.0
"""Liquid density of the INTO-CPS tank (its ``liquid_density`` = 1); crisp."""
_TWO_G = 2.0 * G_M_S2


def water_tank_rhs(x: Sequence[Expr], c: Expr, th: Sequence[Expr]) -> list[Expr]:
    """(W1), th = [q_in, A, r, k_leak]; divisions as products with 1/A and 1/r."""
    inv_a = 1.0 / th[1]
    a = th[0] * inv_a
    b = (1.0 / th[2]) * (G_M_S2 * RHO)
    drain = (b * x[0]) * c
    leak = th[3] * x[0]
    return [(a - drain) - leak]


def _series_flows(x: Sequence[Expr], th: Sequence[Expr], leak: int) -> tuple[Expr, ...]:
    """1/A and the flows q_12, q_23, q_3, q_L of three tanks in series (T1), th[0..4] = A, S_n, a12,
    a23, a3 and th[leak] = k_L; in the order the generated forms compute them."""
    inv_a = 1.0 / th[0]
    k12, k23, k3, kl = th[2] * th[1], th[3] * th[1], th[4] * th[1], th[leak] * th[1]
    d12, d23 = x[0] - x[1], x[1] - x[2]
    q12 = k12 * (sqrt(abs(d12) * _TWO_G) * sign(d12))
    q23 = k23 * (sqrt(abs(d23) * _TWO_G) * sign(d23))
    q3 = k3 * sqrt(pos(x[2]) * _TWO_G)
    ql = kl * sqrt(pos(x[0]) * _TWO_G)
    return inv_a, q12, q23, q3, ql


def three_tank_rhs(x: Sequence[Expr], c: Expr, th: Sequence[Expr]) -> list[Expr]:
    """(T1), th = [A, S_n, a12, a23, a3, Q_p, k_L]; q = k · sgn(d) √(2g|d|), k = a S_n."""
    inv_a, q12, q23, q3, ql = _series_flows(x, th, leak=6)
    pump = th[5] * c
    return [inv_a * ((pump - q12) - ql), inv_a * (q12 - q23), inv_a * (q23 - q3)]


def dts200_rhs(x: Sequence[Expr], u: Sequence[Expr], th: Sequence[Expr]) -> list[Expr]:
    """(D1), th = [A, S_n, a12, a23, a3, Q_1, Q_2, k_L]; u = [pump 1, pump 2]."""
    inv_a, q12, q23, q3, ql = _series_flows(x, th, leak=7)
    pump1, pump2 = th[5] * u[0], th[6] * u[1]
    return [inv_a * ((pump1 - q12) - ql), inv_a * (q12 - q23), inv_a * ((pump2 + q23) - q3)]


WATER_TANK = define("water_tank", water_tank_rhs, n_x=1, n_theta=4)
"""The water tank's right-hand side, written once (:mod:`twinbench.system.expr`)."""
THREE_TANK = define("three_tank", three_tank_rhs, n_x=3, n_theta=7)
"""The three-tank's right-hand side, written once."""
water_tank_f, water_tank_fu = WATER_TANK.derivative, WATER_TANK.derivative_ureal
three_tank_f, three_tank_fu = THREE_TANK.derivative, THREE_TANK.derivative_ureal
DTS200 = define("dts200", dts200_rhs, n_x=3, n_theta=8, n_u=2)
"""The DTS200's right-hand side (two pumps: the command's bits 0 and 1), written once."""


WATER_TANK_MAX_LEVEL_M = 10.0
"""Highest sane level of the single water tank (m): a choice, five times its 2 m upper threshold (the
INTO-CPS model gives no height); an initial level above it is refused as a typo."""
THREE_TANK_HEIGHT_M = 0.62
"""Height of each DTS200 tank (m), as quoted with its other values (module docstring); an initial
level above it would overflow the tank."""


def water_tank() -> PlantModel:
    """The INTO-CPS single water tank: level kept between 1 and 2 m by an on/off drain valve."""
    rhs = WATER_TANK
    f, fu = rhs.derivative, rhs.derivative_ureal
    src = "INTO-CPS-Association/example-single_watertank (WaterTank.SingleWaterTank, mm-OM mm.json)"
    return PlantModel(
        name="water-tank",
        description="INTO-CPS single water tank: level (m) kept in 1-2 m by an on/off drain valve; linear (W1)",
        source=src,
        state_names=("level",),
        unit="m",
        measured=0,
        actuator="valve",
        command_raises=False,
        parameters=(
            Parameter("q_in_m3_per_s", "m³/s", 1.0, 1.01, 0.01, f"{src}: fs_phi = 1.0; twin ± 1 % (choice)", lower=0.0),
            Parameter(
                "area_m2",
                "m²",
                1.0,
                1.0,
                0.005,
                f"{src}: area = 1.0; twin ± 0.5 % (choice)",
                lower=0.0,
                lower_open=True,
            ),
            Parameter(
                "drain_r",
                "Pa·s/m³",
                9.0,
                9.1,
                0.18,
                f"{src}: drain_r = 9; twin ± 2 % (choice)",
                lower=0.0,
                lower_open=True,
            ),
            Parameter("leak_per_s", "1/s", 0.0, 0.0, 0.0, "leak fault's parameter; 0 nominal", lower=0.0),
        ),
        truth_x0=(1.5,),
        state_lower=(0.0,),
        state_upper=(WATER_TANK_MAX_LEVEL_M,),
        twin_x0=(1.5,),
        twin_x0_sigma=(0.01,),
        solver_step_s=0.001,
        control_period_s=0.1,
        duration_s=100.0,
        lower=1.0,
        upper=2.0,
        sensor=AveragedSensor(half_width_c=0.02, n_sensors=2, quantisation_c=0.0),
        reliability_limit=0.012,
        derivative=f,
        derivative_ureal=fu,
        rhs=rhs,
        faults=(
            ParameterFault("leak", "a leak draining 0.2 h m/s from the tank", "leak_per_s", value=0.2),
            ParameterFault("clogged-drain", "the drain's resistance tripled", "drain_r", factor=3.0),
            StuckActuator("stuck-valve", "the drain valve stuck closed", command=0),
        ),
        fault_time_s=50.0,
        q_model=(1e-3**2,),
    )


def three_tank() -> PlantModel:
    """Three tanks in series (DTS200-type), Torricelli outflows; pump on/off keeps h1 in 0.40-0.50 m."""
    rhs = THREE_TANK
    f, fu = rhs.derivative, rhs.derivative_ureal
    dts = "DTS200 three-tank system (Amira), values as quoted in e.g. Theilliol, Noura & Ponsart 2002"
    return PlantModel(
        name="three-tank",
        description="three tanks in series (DTS200-type), Torricelli outflows (T1), pump on/off keeps h1 in 0.40-0.50 m; nonlinear",
        source=dts,
        state_names=("h1", "h2", "h3"),
        unit="m",
        measured=0,
        actuator="pump",
        command_raises=True,
        parameters=(
            Parameter(
                "area_m2",
                "m²",
                0.0154,
                0.0154,
                0.0154 * 0.005,
                f"{dts}: A = 0.0154 m²; twin ± 0.5 % (choice)",
                lower=0.0,
                lower_open=True,
            ),
            Parameter(
                "pipe_area_m2",
                "m²",
                5e-5,
                5e-5,
                5e-7,
                f"{dts}: S_n = 5e-5 m²; twin ± 1 % (choice)",
                lower=0.0,
                lower_open=True,
            ),
            Parameter(
                "a12",
                "1",
                0.5,
                0.51,
                0.01,
                "outflow coefficient 1→2, choice in the quoted range; twin ± 2 %",
                lower=0.0,
            ),
            Parameter("a23", "1", 0.5, 0.5, 0.01, "outflow coefficient 2→3, choice; twin ± 2 %", lower=0.0),
            Parameter("a3", "1", 0.6, 0.6, 0.012, "outflow coefficient of tank 3, choice; twin ± 2 %", lower=0.0),
            Parameter(
                "pump_m3_per_s",
                "m³/s",
                1e-4,
                1.01e-4,
                1e-6,
                f"{dts}: Q_max = 1e-4 m³/s; twin ± 1 % (choice)",
                lower=0.0,
            ),
            Parameter(
                "leak1",
                "1",
                0.0,
                0.0,
                0.0,
                "leak fault's parameter (a hole of k_L S_n in tank 1); 0 nominal",
                lower=0.0,
            ),
        ),
        truth_x0=(0.40, 0.25, 0.10),
        state_lower=(0.0, 0.0, 0.0),
        state_upper=(THREE_TANK_HEIGHT_M,) * 3,
        twin_x0=(0.40, 0.25, 0.10),
        twin_x0_sigma=(0.002, 0.005, 0.005),
        solver_step_s=0.001,
        control_period_s=1.0,
        duration_s=1200.0,
        lower=0.40,
        upper=0.50,
        sensor=AveragedSensor(half_width_c=0.005, n_sensors=2, quantisation_c=0.0),
        reliability_limit=0.003,
        derivative=f,
        derivative_ureal=fu,
        rhs=rhs,
        faults=(
            ParameterFault("leak", "a leak in tank 1 (a hole of 0.3 S_n)", "leak1", value=0.3),
            ParameterFault("clogged-pipe", "the pipe 1→2 clogged to 30 % of its flow", "a12", factor=0.3),
            ParameterFault("pump-loss", "the pump delivers half its flow", "pump_m3_per_s", factor=0.5),
            StuckActuator("stuck-pump", "the pump stuck off", command=0),
        ),
        fault_time_s=600.0,
        q_model=(2e-4**2, 2e-4**2, 2e-4**2),
    )


def dts200() -> PlantModel:
    """The DTS200 three-tank: two pumps keep h1 in 0.40-0.50 m and h3 in 0.20-0.30 m, three level sensors."""
    rhs = DTS200
    dts = "DTS200 three-tank system (Amira), values as quoted in e.g. Theilliol, Noura & Ponsart 2002"
    three = three_tank()  # the same tanks, pipes, sensors, clock and limits
    by_name = {q.name: q for q in three.parameters}
    pump = by_name["pump_m3_per_s"]
    return dataclasses.replace(
        three,
        name="dts200",
        description="DTS200 three-tank (Amira): pumps on tanks 1 and 3, all three levels measured, h1 and h3 controlled; nonlinear (D1)",
        actuator="pump1",
        parameters=(
            *(by_name[k] for k in ("area_m2", "pipe_area_m2", "a12", "a23", "a3")),
            dataclasses.replace(pump, name="pump1_m3_per_s"),
            Parameter(
                "pump2_m3_per_s",
                "m³/s",
                1e-4,
                0.99e-4,
                1e-6,
                f"{dts}: Q_max = 1e-4 m³/s; twin ± 1 % (choice)",
                lower=0.0,
            ),
            by_name["leak1"],
        ),
        truth_x0=(0.42, 0.33, 0.22),
        twin_x0=(0.42, 0.33, 0.22),
        twin_x0_sigma=(0.002, 0.005, 0.002),
        derivative=rhs.derivative,
        derivative_ureal=rhs.derivative_ureal,
        rhs=rhs,
        outputs=(Output("h1", 0), Output("h2", 1), Output("h3", 2)),
        actuators=(Actuator("pump1", "h1", 0.40, 0.50), Actuator("pump2", "h3", 0.20, 0.30)),
        faults=(
            *(f for f in three.faults if f.name in ("leak", "clogged-pipe")),
            ParameterFault("pump1-loss", "pump 1 delivers half its flow", "pump1_m3_per_s", factor=0.5),
            StuckActuator("stuck-pump2", "pump 2 stuck off", command=0, actuator="pump2"),
        ),
    )


MODELS = {"water-tank": water_tank, "three-tank": three_tank, "dts200": dts200}
"""The plant models defined here: name -> factory."""
