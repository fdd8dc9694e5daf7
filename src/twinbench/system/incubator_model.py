"""The incubator as a plant model of the one protocol (:mod:`twinbench.system.model`).

Its presets (:data:`twinbench.system.plants.PRESETS`) are parameter sets of one model: the
two-state Newton-cooling box of the paper (Sec. 3), with the reference's order of operations::

    P_th = G_heater (Th − T),  P_ob = G_box (T − T_room)
    dT/dt  = (1/C_air) (P_th − P_ob)                                                     (I1)
    dTh/dt = (1/C_heater) (c V I − P_th)                                                  (I2)

θ = (C_air, G_box, C_heater, G_heater, V, I, T_room): the six parameters of
:class:`~twinbench.system.plants.IncubatorParams` in their order, then the room temperature (°C;
crisp, σ 0, as the authors' code; ``[plant.twin_sigma] t_room_c = 0.289`` makes the twin's a
random variable as the paper's Sec. 4.1, T − T_room then carrying √(σ_T² + σ_room²)). The crisp form is ``lockstep._truth_step``'s arithmetic and the UReal form
``lockstep.twin_step_paper``'s (1/C as ``(1, 0).divideBy(C)``, P_on = V·I, the heater power as
c·P_on), so the generic engines step the same numbers as the incubator's own kernels.

A preset with ``shared_initial_object`` (the paper's) takes :func:`incubator_fu_shared`, which
reproduces the reference's first step (T and Th one UReal object, so Th − T has σ 0). What the
model does not carry (yet): the lid-opening fault (an interval), and a calibrated preset's
parameter correlations and process noise (the paper twin ignores them).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from twinbench.core.arith import u_div, u_mul, u_scale, u_sub
from twinbench.system.model import Parameter, ParameterFault, PlantModel, derivative, derivative_ureal
from twinbench.system.sensors import AveragedSensor

if TYPE_CHECKING:
    from twinbench.system.plants import PlantPreset
    from twinbench.system.scenario import Scenario

UNITS = {
    "c_air_j_per_k": "J/K",
    "g_box_w_per_k": "W/K",
    "c_heater_j_per_k": "J/K",
    "g_heater_w_per_k": "W/K",
    "v_heater_v": "V",
    "i_heater_a": "A",
}
"""Units of the six parameters (their names carry them too)."""


@derivative
def incubator_f(x: np.ndarray, c: float, th: np.ndarray, out: np.ndarray) -> None:
    inv_ca = 1.0 / th[0]
    inv_ch = 1.0 / th[2]
    p_on = th[4] * th[5]
    pth = th[3] * (x[1] - x[0])
    pob = th[1] * (x[0] - th[6])
    out[0] = inv_ca * (pth - pob)
    out[1] = inv_ch * (c * p_on - pth)


@njit(cache=True, inline="always", error_model="numpy")
def _fu_given_difference(
    xm: np.ndarray,
    xs: np.ndarray,
    c: float,
    tm: np.ndarray,
    ts: np.ndarray,
    d_x: float,
    d_u: float,
    om: np.ndarray,
    os: np.ndarray,
) -> None:
    """The incubator's UReal right-hand side given Th − T as ``d_x ± d_u`` (the one step
    :func:`incubator_fu` and :func:`incubator_fu_shared` take differently)."""
    ca_x, ca_u = u_div(1.0, 0.0, tm[0], ts[0])
    ch_x, ch_u = u_div(1.0, 0.0, tm[2], ts[2])
    p_x, p_u = u_mul(tm[4], ts[4], tm[5], ts[5])
    hp_x, hp_u = u_scale(p_x, p_u, c)
    pth_x, pth_u = u_mul(tm[3], ts[3], d_x, d_u)
    tph_x, tph_u = u_sub(hp_x, hp_u, pth_x, pth_u)
    dr_x, dr_u = u_sub(xm[0], xs[0], tm[6], ts[6])  # T − T_room: crisp T_room (σ 0) gives σ_T itself
    pob_x, pob_u = u_mul(tm[1], ts[1], dr_x, dr_u)
    tpb_x, tpb_u = u_sub(pth_x, pth_u, pob_x, pob_u)
    om[0], os[0] = u_mul(ca_x, ca_u, tpb_x, tpb_u)
    om[1], os[1] = u_mul(ch_x, ch_u, tph_x, tph_u)


@derivative_ureal
def incubator_fu(
    xm: np.ndarray, xs: np.ndarray, c: float, tm: np.ndarray, ts: np.ndarray, om: np.ndarray, os: np.ndarray
) -> None:
    d_x, d_u = u_sub(xm[1], xs[1], xm[0], xs[0])
    _fu_given_difference(xm, xs, c, tm, ts, d_x, d_u, om, os)


@derivative_ureal
def incubator_fu_shared(
    xm: np.ndarray, xs: np.ndarray, c: float, tm: np.ndarray, ts: np.ndarray, om: np.ndarray, os: np.ndarray
) -> None:
    """:func:`incubator_fu` with the reference's shared-initial-object quirk: while T and Th are
    one UReal (the paper preset's start, ``setT(CAir); setTHeater(CAir)``), Th − T has σ 0 (UReal's
    ``r == this`` rule). Equal mean and σ stand for "one object": they coincide only at the start."""
    if xm[1] == xm[0] and xs[1] == xs[0]:
        d_x, d_u = xm[1] - xm[0], 0.0
    else:
        d_x, d_u = u_sub(xm[1], xs[1], xm[0], xs[0])
    _fu_given_difference(xm, xs, c, tm, ts, d_x, d_u, om, os)


def from_preset(preset: PlantPreset, *, reliability_limit_c: float, sensor: AveragedSensor | None = None) -> PlantModel:
    """The incubator model with ``preset``'s numbers (its clock, band, initial states, truth, twin ± σ)
    and MDTS's limit (°C; :data:`twinbench.system.plants.RELIABILITY_LIMIT_C` is the paper's); the
    paper's sensor (two averaged DS18S20, ±0.5 °C) unless ``sensor`` is given."""
    truth, twin, sig = preset.truth.as_array(), preset.twin.as_array(), preset.twin_sigma.as_array()
    names = [f.name for f in dataclasses.fields(preset.truth)]
    params = tuple(
        Parameter(
            n, UNITS[n], float(truth[i]), float(twin[i]), float(sig[i]), preset.source, lower=0.0, lower_open=True
        )  # heat capacities, conductances, voltage and current: > 0
        for i, n in enumerate(names)
    ) + (
        Parameter(
            "t_room_c",
            "°C",
            preset.t_room_c,
            preset.t_room_c,
            0.0,
            f"{preset.name}: T_room, crisp (the paper's Sec. 4.1: σ 0.289 °C)",
        ),
    )
    ti, wi = preset.truth_initial, preset.twin_initial
    return PlantModel(
        name="incubator" if preset.name == "paper" else f"incubator:{preset.name}",
        description="the heated incubator of the paper (two-state Newton cooling, bang-bang heater) (I1)-(I2)",
        source=preset.source,
        state_names=("T", "Th"),
        unit="°C",
        measured=0,
        actuator="heater",
        command_raises=True,
        parameters=params,
        truth_x0=(ti.t_c, ti.th_c),
        twin_x0=(wi.t_c, wi.th_c),
        twin_x0_sigma=(wi.t_sigma_c, wi.th_sigma_c),
        solver_step_s=preset.solver_step_s,
        control_period_s=preset.control_period_s,
        duration_s=preset.duration_s,
        lower=preset.lower_c,
        upper=preset.upper_c,
        sensor=AveragedSensor(half_width_c=0.5, n_sensors=2, quantisation_c=0.0) if sensor is None else sensor,
        reliability_limit=reliability_limit_c,
        derivative=incubator_f,
        derivative_ureal=incubator_fu_shared if preset.shared_initial_object else incubator_fu,
        faults=(
            ParameterFault("insulation-loss", "G_box × 2: the box's insulation breaks", "g_box_w_per_k", factor=2.0),
            ParameterFault("heater-power-loss", "the heater current halves", "i_heater_a", factor=0.5),
        ),
        fault_time_s=preset.duration_s / 2,
    )


def from_scenario(scenario: Scenario) -> PlantModel:
    """The incubator model of an incubator :class:`~twinbench.system.scenario.Scenario`: its preset,
    sensor, controller band and confidence, and reliability limit (what a plug-in written against
    the plant-model protocol, ``model_factory(model)``, is given on the incubator's own engines)."""
    m = from_preset(scenario.plant, reliability_limit_c=scenario.reliability_limit_c, sensor=scenario.sensor)
    c = scenario.controller
    return dataclasses.replace(m, lower=c.lower_c, upper=c.upper_c, confidence=c.confidence)
