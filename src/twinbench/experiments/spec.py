"""Experiment files (TOML): typed records that reproduce a run exactly, and their sweeps.

An experiment file names a plant preset (with overrides), the sensor, the controller, the
approaches and detectors to compare, faults, runs, duration, seed and the propagation semantics::

    name = "paper-nominal"
    runs = 100
    seed = 0
    duration_s = 2500.0
    semantics = "paper"            # or "linear": UADT/MDTS run as UADT-L/MDTS-L
    approaches = ["PT", "UAPT", "UADT", "MDTS", "KF"]   # or plug-ins: an entry-point name or
                                   # "package.module:factory" (see twinbench.core.registry)
    detectors = ["consistency"]    # optional; each runs on every approach with a model (a plug-in
                                   # detector: on the per-tick ones, not the lock-step UADT/MDTS)

    [plant]
    preset = "paper"               # a name (or plug-in, or "module:factory"), or a preset file
                                   # path (relative to this file)
    [plant.truth]                  # optional overrides, same keys as the preset's records
    g_box_w_per_k = 0.8

    [sensor]                       # optional
    half_width_c = 0.5
    n_sensors = 2
    quantisation_c = 0.0
    period_s = 0.0                 # optional: seconds between samples (the paper's DS18S20: 2);
                                   # 0 reads at every tick and MDTS reset (the authors' code);
                                   # GT, PT, UAPT, UADT and MDTS on an incubator preset only

    [controller]                   # optional; default band from the preset, confidence 0.95
    confidence = 0.95

    [mdts]
    reliability_limit_c = 0.3
    fuse_when = "always"           # optional: "always" (authors' code) or "consistent" (the
                                   # paper's text: fuse and reset only consistent pairs; MDTS only)

    [[faults]]                     # optional, any number
    kind = "insulation_loss"
    start_s = 600.0
    g_box_factor = 8.108

    [ensemble]                     # optional: EnKF members, PF particles (defaults: 100 each)
    members = 100
    particles = 100

    [triggers]                     # optional: thresholds of VKF, IKF, PKF (defaults: theirs)
    vkf_threshold_c2 = 0.09
    ikf_delta_c = 0.5
    pkf_period_ticks = 10

    [sweep]                        # optional: grids, expanded into independent points
    "mdts.reliability_limit_c" = [0.1, 0.2, 0.3]

    sweep_mode = "product"         # optional, top level: "product" (every combination of the
                                   # grids) or "zip" (grids of equal length, point i takes the
                                   # i-th value of each: one 1-D sweep per approach side by side)

A plant model (:mod:`twinbench.system.model`: ``water-tank``, ``three-tank``, a plug-in or
``"module:factory"``) is named with ``model`` instead of ``preset``; it runs in
:mod:`twinbench.engines.model_loop`, with overrides by the model's own names (see
:class:`ModelSetup`, ``docs/experiments.md``)::

    [plant]
    model = "three-tank"
    solver_step_s = 0.001          # optional
    [plant.truth]                  # optional: parameters by name (truth, twin, twin_sigma)
    a12 = 0.45
    [plant.twin_initial]           # optional: states by name (truth_initial, twin_initial,
    h1 = 0.41                      # twin_initial_sigma)

    [controller]                   # lower_c, upper_c, confidence; [sensor], [mdts] as above:
    upper_c = 0.52                 # every "_c" key is in the model's unit (m for the tanks)

    [[faults]]                     # one of the plant's faults by name (twinbench list), and/or the
    kind = "leak"                  # shared sensor_bias / stuck_sensor
    start_s = 600.0                # optional: default the model's fault time

Unknown keys, wrong types and out-of-range values give one line naming the key path (exit 2).
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

from twinbench.baselines.sampling import SAMPLING, EnsembleSettings
from twinbench.baselines.triggered_kf import TRIGGERED, TriggerSettings
from twinbench.core import writes
from twinbench.core.arith import FUSE_WHEN
from twinbench.core.errors import TwinbenchError
from twinbench.core.registry import Registry
from twinbench.core.textfiles import read_toml
from twinbench.detectors import base as detectors_mod
from twinbench.estimators import approaches as approaches_mod
from twinbench.estimators.approaches import ParamValue, approach
from twinbench.system import plants
from twinbench.system.controllers import BangBang
from twinbench.system.faults import FAULT_KINDS, Fault, SensorBias, StuckSensor
from twinbench.system.model import PlantModel
from twinbench.system.scenario import Scenario
from twinbench.system.sensors import AveragedSensor

if TYPE_CHECKING:
    from twinbench.engines.model_loop import ModelScenario

SEMANTICS_MAP = {"linear": {"UADT": "UADT-L", "MDTS": "MDTS-L"}}
"""Approach names that change implementation with the semantics."""

TOP_KEYS = {
    "name": str,
    "description": str,
    "runs": int,
    "seed": int,
    "duration_s": float,
    "semantics": str,
    "approaches": list,
    "detectors": list,
    "plant": dict,
    "sensor": dict,
    "controller": dict,
    "mdts": dict,
    "faults": list,
    "sweep": dict,
    "numerical_error": bool,
    "triggers": dict,
    "sweep_mode": str,
    "ensemble": dict,
    "approach_params": dict,
}
DEFAULTS: dict[str, object] = {
    "runs": 100,
    "seed": 0,
    "semantics": "paper",
    "description": "",
    "preset": "paper",
    "sweep_mode": "product",
}
"""Values of the optional top-level keys (and ``plant.preset``) when a file leaves them out."""

SWEEPABLE = (
    "mdts.reliability_limit_c",
    "controller.confidence",
    "sensor.half_width_c",
    "sensor.n_sensors",
    "sensor.quantisation_c",
    "sensor.period_s",
    "duration_s",
    "faults.0.g_box_factor",
    "faults.0.start_s",
    "faults.0.bias_c",
    "faults.0.power_factor",
    "triggers.vkf_threshold_c2",
    "triggers.ikf_delta_c",
    "triggers.pkf_period_ticks",
    "ensemble.members",
    "ensemble.particles",
)
"""Key paths a ``[sweep]`` table may list."""
WHOLE_SWEEPS = ("sensor.n_sensors", "triggers.pkf_period_ticks", "ensemble.members", "ensemble.particles")
"""Swept key paths whose values are whole numbers."""
SWEEP_MODES = ("product", "zip")


MODEL_PLANT_KEYS = (
    "model",
    "truth",
    "twin",
    "twin_sigma",
    "truth_initial",
    "twin_initial",
    "twin_initial_sigma",
    "solver_step_s",
)
"""Keys of ``[plant]`` when it names a plant model (``model = NAME``)."""
SENSOR_FAULTS: dict[str, type] = {"sensor_bias": SensorBias, "stuck_sensor": StuckSensor}
"""The shared fault kinds that act on a plant model (its sensor); its other faults are its own, by name."""

Pairs = tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class ModelSetup:
    """A plant model as an experiment file sets it up, every value resolved (picklable: a task
    rebuilds the :class:`~twinbench.engines.model_loop.ModelScenario` with :meth:`build`).

    ``plant`` is the name the file gives (registry name or ``"module:factory"``); the name-value
    pairs hold every parameter and state of the model, in its order, overridden or not.
    """

    plant: str
    unit: str
    """The model's state unit (every ``_c`` key and column reads in it); for readers of manifest.json."""
    truth: Pairs
    twin: Pairs
    twin_sigma: Pairs
    truth_initial: Pairs
    twin_initial: Pairs
    twin_initial_sigma: Pairs
    solver_step_s: float
    sensor: AveragedSensor
    lower_c: float
    upper_c: float
    confidence: float
    reliability_limit_c: float
    duration_s: float
    numerical_error: bool
    fault: str | None = None
    """One of the plant's faults (:attr:`PlantModel.faults`) by name, from ``fault_start_s``."""
    fault_start_s: float = 0.0
    sensor_faults: tuple[SensorBias | StuckSensor, ...] = ()
    fuse_when: str = "always"
    """``[mdts] fuse_when`` (:attr:`twinbench.system.scenario.Scenario.fuse_when`)."""

    def model(self) -> PlantModel:
        """The plant model with the overrides applied."""
        m = plants.plant_model(self.plant)
        params = tuple(
            dataclasses.replace(
                p,
                truth=dict(self.truth)[p.name],
                twin=dict(self.twin)[p.name],
                twin_sigma=dict(self.twin_sigma)[p.name],
            )
            for p in m.parameters
        )
        return dataclasses.replace(
            m,
            parameters=params,
            truth_x0=tuple(v for _, v in self.truth_initial),
            twin_x0=tuple(v for _, v in self.twin_initial),
            twin_x0_sigma=tuple(v for _, v in self.twin_initial_sigma),
            solver_step_s=self.solver_step_s,
            sensor=self.sensor,
            lower=self.lower_c,
            upper=self.upper_c,
            confidence=self.confidence,
            reliability_limit=self.reliability_limit_c,
        )

    def build(self) -> ModelScenario:
        """The closed-loop set-up :func:`twinbench.engines.model_loop.run` takes."""
        from twinbench.engines.model_loop import ModelScenario  # here: incubator files never import it

        return ModelScenario(
            self.model(),
            self.duration_s,
            self.reliability_limit_c,
            numerical_error=self.numerical_error,
            fault=self.fault,
            fault_start_s=self.fault_start_s,
            sensor_faults=self.sensor_faults,
            fuse_when=self.fuse_when,
        )

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s / self.solver_step_s)) + 1

    @property
    def n_ticks(self) -> int:
        return self.build().n_ticks

    def first_fault_time(self) -> float | None:
        """The earliest start of the plant's and the sensor faults (None: fault-free)."""
        starts = [f.start_s for f in self.sensor_faults] + ([self.fault_start_s] if self.fault else [])
        return min(starts, default=None)


@dataclass(frozen=True)
class Experiment:
    """A resolved experiment: one grid point (``point`` holds the swept values, if any)."""

    name: str
    description: str
    scenario: Scenario | ModelSetup
    """The incubator's scenario (``[plant] preset``), or a plant model's set-up (``[plant] model``)."""
    approaches: tuple[str, ...]
    detectors: tuple[str, ...]
    runs: int
    seed: int
    semantics: str
    point: tuple[tuple[str, float], ...] = field(default=())
    triggers: TriggerSettings | None = None
    """Thresholds of the triggered filters (VKF, IKF, PKF) from ``[triggers]``; None: their defaults."""
    ensemble: EnsembleSettings | None = None
    """Member / particle counts of EnKF and PF from ``[ensemble]``; None: their defaults."""
    approach_params: tuple[tuple[str, tuple[tuple[str, ParamValue], ...]], ...] = ()
    """``[approach_params.NAME]``: keyword arguments of plug-in approaches' factories, by approach."""

    def approach(self, name: str) -> approaches_mod.Approach:
        """The listed approach ``name`` with its ``[approach_params.NAME]`` bound (:meth:`Approach.with_params`)."""
        params = dict(self.approach_params)
        return approach(name).with_params(params[name]) if name in params else approach(name)


def _opt(data: dict[str, object], key: str) -> object:
    """``data[key]``, or its documented default from :data:`DEFAULTS`."""
    return data[key] if key in data else DEFAULTS[key]


def _err(where: str, msg: str) -> TwinbenchError:
    return TwinbenchError(f"{where}: {msg}")


def _check_type(where: str, value: object, kind: type) -> object:
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _err(where, f"expected a number, got {value!r}")
        if value != value:
            raise _err(where, "expected a number, got nan")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _err(where, f"expected a whole number, got {value!r}")
        return value
    if not isinstance(value, kind):
        raise _err(where, f"expected {kind.__name__}, got {value!r}")
    return value


def _record(cls: type, table: object, where: str, base: object | None = None) -> object:
    """Build record ``cls`` from a TOML table (overriding ``base``), errors naming key paths."""
    if not isinstance(table, dict):
        raise _err(where, "expected a table")
    names = {f.name: f for f in fields(cls)}
    values = {} if base is None else {k: getattr(base, k) for k in names}
    for k, v in table.items():
        if k not in names:
            raise _err(f"{where}.{k}", f"unknown key (known: {', '.join(names)})")
        kind = int if names[k].type in ("int", int) else float
        values[k] = _check_type(f"{where}.{k}", v, kind)
    missing = [k for k in names if k not in values and names[k].default is dataclasses.MISSING]
    if missing:
        raise _err(f"{where}.{missing[0]}", "missing")
    try:
        return cls(**values)
    except TwinbenchError as exc:
        raise _err(where, str(exc)) from None
    except TypeError as exc:
        raise _err(where, str(exc)) from None


def _plant(table: object, where: str, here: Path) -> plants.PlantPreset:
    if not isinstance(table, dict):
        raise _err(where, "expected a table")
    allowed = {"preset", "truth", "twin", "twin_sigma", "truth_initial", "twin_initial", "t_room_c", "solver_step_s"}
    for k in table:
        if k not in allowed:
            raise _err(f"{where}.{k}", f"unknown key (known: {', '.join(sorted(allowed))})")
    name = table["preset"] if "preset" in table else DEFAULTS["preset"]
    _check_type(f"{where}.preset", name, str)
    if not str(name).endswith(".toml") and str(name) in plants.MODELS:
        raise _err(f"{where}.preset", f"{name!r} is a plant model, not an incubator preset: write model = {name!r}")
    if str(name).endswith(".toml") and not Path(str(name)).is_absolute():
        name = str(here / str(name))
    try:
        p = plants.preset(str(name))
    except TwinbenchError as exc:
        raise _err(f"{where}.preset", str(exc)) from None
    changes: dict[str, object] = {}
    for k, cls in (
        ("truth", plants.IncubatorParams),
        ("twin", plants.IncubatorParams),
        ("twin_sigma", plants.ParamUncertainty),
        ("truth_initial", plants.InitialState),
        ("twin_initial", plants.InitialState),
    ):
        if k in table:
            changes[k] = _record(cls, table[k], f"{where}.{k}", getattr(p, k))
    for k in ("t_room_c", "solver_step_s"):
        if k in table:
            changes[k] = _check_type(f"{where}.{k}", table[k], float)
    try:
        return dataclasses.replace(p, **changes)  # type: ignore[arg-type]
    except TwinbenchError as exc:
        raise _err(where, str(exc)) from None


MDTS_KEYS = ("reliability_limit_c", "fuse_when")
"""Keys of ``[mdts]``."""


def _mdts(data: dict[str, object], where: str, default_limit: float) -> tuple[float, str]:
    """``[mdts]``: (reliability_limit_c (> 0) or ``default_limit``, fuse_when or ``"always"``)."""
    limit, fuse_when = default_limit, FUSE_WHEN[0]
    if "mdts" in data:
        m = data["mdts"]
        assert isinstance(m, dict)
        for k in m:
            if k not in MDTS_KEYS:
                raise _err(f"{where}: mdts.{k}", f"unknown key (known: {', '.join(MDTS_KEYS)})")
        if "reliability_limit_c" in m:
            limit = float(_check_type(f"{where}: mdts.reliability_limit_c", m["reliability_limit_c"], float))  # type: ignore[arg-type]
            if not limit > 0:
                raise _err(f"{where}: mdts.reliability_limit_c", f"must be > 0, got {limit!r}")
        if "fuse_when" in m:
            fuse_when = str(_check_type(f"{where}: mdts.fuse_when", m["fuse_when"], str))
            if fuse_when not in FUSE_WHEN:
                raise _err(f"{where}: mdts.fuse_when", f"expected one of {', '.join(FUSE_WHEN)}, got {fuse_when!r}")
    return limit, fuse_when


def _check_fuse_when(fuse_when: str, names: tuple[str, ...], where: str) -> None:
    """``fuse_when = "consistent"`` gates the paper-semantics MDTS only: refused (one line) for a
    list without MDTS or with MDTS-L, whose linear twin fuses at every tick."""
    if fuse_when == FUSE_WHEN[0]:
        return
    if "MDTS-L" in names:
        raise _err(
            where,
            f"fuse_when = {fuse_when!r} gates the paper-semantics MDTS only, and MDTS-L is listed "
            "(its linear twin fuses at every tick): run it from a file without fuse_when",
        )
    if "MDTS" not in names:
        raise _err(where, f"fuse_when = {fuse_when!r}: no listed approach is MDTS, the one it applies to")


def _check_sensor_period(scenario: Scenario | ModelSetup, names: tuple[str, ...], where: str) -> None:
    """A sensor period is modelled in the incubator's lock-step loop only: refused (one line) for a
    listed approach that is not GT, PT, UAPT, UADT or the paper MDTS (a plant model refuses it
    itself, :class:`~twinbench.engines.model_scenario.ModelScenario`)."""
    period = scenario.sensor.period_s
    if period == 0 or isinstance(scenario, ModelSetup):
        return
    other = [n for n in names if approach(n).code is None]
    if other:
        raise _err(
            where,
            f"{period:g}: a sensor period is modelled in the lock-step loop of GT, PT, UAPT, UADT and MDTS only; "
            f"not for {', '.join(other)}",
        )


def _incubator_scenario(data: dict[str, object], where: str, here: Path, semantics: str) -> Scenario:
    """The incubator's scenario of a file whose ``[plant]`` names a preset (or is absent)."""
    plant = _plant(data["plant"], f"{where}: plant", here) if "plant" in data else plants.paper()
    sensor = _record(AveragedSensor, data["sensor"], f"{where}: sensor") if "sensor" in data else AveragedSensor()
    ctrl_base = BangBang(lower_c=plant.lower_c, upper_c=plant.upper_c, confidence=0.95)
    controller = (
        _record(BangBang, data["controller"], f"{where}: controller", ctrl_base) if "controller" in data else ctrl_base
    )
    limit, fuse_when = _mdts(data, where, plants.RELIABILITY_LIMIT_C)
    duration = float(data["duration_s"]) if "duration_s" in data else plant.duration_s  # type: ignore[arg-type]
    faults = _faults(data["faults"], f"{where}: faults") if "faults" in data else ()
    try:
        scenario = Scenario(
            plant=plant,
            sensor=sensor,
            controller=controller,
            reliability_limit_c=limit,
            duration_s=duration,
            numerical_error=bool(data["numerical_error"]) if "numerical_error" in data else semantics == "paper",
            faults=faults,
            fuse_when=fuse_when,
        )
    except TwinbenchError as exc:
        raise _err(where, str(exc)) from None
    try:
        scenario.compiled_faults()
    except TwinbenchError as exc:
        raise _err(f"{where}: faults", str(exc)) from None
    return scenario


def _pairs(table: object, where: str, names: tuple[str, ...], base: Pairs, what: str) -> Pairs:
    """``base`` (name-value pairs in the model's order) with the numbers of a TOML table by name."""
    if not isinstance(table, dict):
        raise _err(where, "expected a table")
    values = dict(base)
    for k, v in table.items():
        if k not in values:
            raise _err(f"{where}.{k}", f"unknown {what} (known: {', '.join(names)})")
        values[k] = float(_check_type(f"{where}.{k}", v, float))  # type: ignore[arg-type]
    return tuple((n, values[n]) for n in names)


def _model_faults(
    items: object, where: str, model: PlantModel, duration_s: float
) -> tuple[str | None, float, tuple[SensorBias | StuckSensor, ...]]:
    """``[[faults]]`` on a plant model: at most one of its own faults by name (``kind``, optional
    ``start_s``: default the model's fault time) and the shared sensor faults (one of each kind)."""
    if not isinstance(items, list):
        raise _err(where, "expected an array of tables ([[faults]])")
    own = tuple(f.name for f in model.faults)
    fault: str | None = None
    start = 0.0
    sensor: list[SensorBias | StuckSensor] = []
    for i, item in enumerate(items):
        w = f"{where}[{i}]"
        if not isinstance(item, dict):
            raise _err(w, "expected a table")
        kind = item["kind"] if "kind" in item else None
        rest = {k: v for k, v in item.items() if k != "kind"}
        if isinstance(kind, str) and kind in own:
            if fault is not None:
                raise _err(f"{w}.kind", f"plant {model.name} runs one of its faults at a time ({fault} is listed)")
            for k in rest:
                if k != "start_s":
                    raise _err(f"{w}.{k}", f"unknown key (known: kind, start_s; {kind} is sized by the plant)")
            start = model.fault_time_s
            if "start_s" in rest:
                start = float(_check_type(f"{w}.start_s", rest["start_s"], float))  # type: ignore[arg-type]
            if not 0.0 <= start < duration_s:
                raise _err(f"{w}.start_s", f"{start:g} is not inside the run [0, {duration_s:g}) s")
            fault = kind
        elif isinstance(kind, str) and kind in SENSOR_FAULTS:
            if any(isinstance(f, SENSOR_FAULTS[kind]) for f in sensor):
                raise _err(f"{w}.kind", f"{kind} listed twice (one of each sensor fault)")
            sensor.append(_record(SENSOR_FAULTS[kind], rest, w))  # type: ignore[arg-type]
        else:
            raise _err(
                f"{w}.kind",
                f"plant {model.name} has no fault {kind!r} (its own: {', '.join(own) or 'none'}; "
                f"shared: {', '.join(SENSOR_FAULTS)})",
            )
    return fault, start, tuple(sensor)


def _model_setup(data: dict[str, object], where: str, semantics: str) -> ModelSetup:
    """The set-up of a file whose ``[plant]`` names a plant model (``model = NAME``)."""
    table = data["plant"]
    assert isinstance(table, dict)
    w = f"{where}: plant"
    if "preset" in table:
        raise _err(f"{w}.preset", "give either preset (the incubator) or model (a plant model), not both")
    for k in table:
        if k not in MODEL_PLANT_KEYS:
            raise _err(f"{w}.{k}", f"unknown key for a plant model (known: {', '.join(MODEL_PLANT_KEYS)})")
    name = str(_check_type(f"{w}.model", table["model"], str))
    try:
        m = plants.plant_model(name)
    except TwinbenchError as exc:
        raise _err(f"{w}.model", str(exc)) from None
    pn, sn = m.param_names, m.state_names
    pairs: dict[str, Pairs] = {
        "truth": tuple(zip(pn, (p.truth for p in m.parameters))),
        "twin": tuple(zip(pn, (p.twin for p in m.parameters))),
        "twin_sigma": tuple(zip(pn, (p.twin_sigma for p in m.parameters))),
        "truth_initial": tuple(zip(sn, m.truth_x0)),
        "twin_initial": tuple(zip(sn, m.twin_x0)),
        "twin_initial_sigma": tuple(zip(sn, m.twin_x0_sigma)),
    }
    for k in pairs:
        if k in table:
            names, what = (pn, "parameter") if k in ("truth", "twin", "twin_sigma") else (sn, "state")
            pairs[k] = _pairs(table[k], f"{w}.{k}", names, pairs[k], what)
    step = (
        float(_check_type(f"{w}.solver_step_s", table["solver_step_s"], float))
        if "solver_step_s" in table
        else m.solver_step_s
    )  # type: ignore[arg-type]
    sensor = _record(AveragedSensor, data["sensor"], f"{where}: sensor", m.sensor) if "sensor" in data else m.sensor
    ctrl_base = BangBang(lower_c=m.lower, upper_c=m.upper, confidence=m.confidence)
    ctrl = (
        _record(BangBang, data["controller"], f"{where}: controller", ctrl_base) if "controller" in data else ctrl_base
    )
    assert isinstance(sensor, AveragedSensor) and isinstance(ctrl, BangBang)
    duration = float(data["duration_s"]) if "duration_s" in data else m.duration_s  # type: ignore[arg-type]
    if not duration > 0:
        raise _err(f"{where}: duration_s", f"must be > 0, got {duration!r}")
    fault, start, sensor_faults = (
        _model_faults(data["faults"], f"{where}: faults", m, duration) if "faults" in data else (None, 0.0, ())
    )
    limit, fuse_when = _mdts(data, where, m.reliability_limit)
    setup = ModelSetup(
        plant=name,
        unit=m.unit,
        truth=pairs["truth"],
        twin=pairs["twin"],
        twin_sigma=pairs["twin_sigma"],
        truth_initial=pairs["truth_initial"],
        twin_initial=pairs["twin_initial"],
        twin_initial_sigma=pairs["twin_initial_sigma"],
        solver_step_s=step,
        sensor=sensor,
        lower_c=ctrl.lower_c,
        upper_c=ctrl.upper_c,
        confidence=ctrl.confidence,
        reliability_limit_c=limit,
        duration_s=duration,
        numerical_error=bool(data["numerical_error"]) if "numerical_error" in data else semantics == "paper",
        fault=fault,
        fault_start_s=start,
        sensor_faults=sensor_faults,
        fuse_when=fuse_when,
    )
    try:
        setup.build()  # every check of the model and the scenario, before anything runs
    except TwinbenchError as exc:
        raise _err(f"{where}: plant", str(exc)) from None
    return setup


def _check_on_model(a: approaches_mod.Approach, setup: ModelSetup, where: str) -> None:
    """An approach must apply to the plant model (one line if not); a plug-in's estimator is built once."""
    if a.code is not None or (a.builtin and a.model_factory is not None):
        return
    try:
        a.make_model_estimator(setup.model())
    except TwinbenchError as exc:
        raise _err(where, str(exc)) from None


def _faults(items: object, where: str) -> tuple[Fault, ...]:
    if not isinstance(items, list):
        raise _err(where, "expected an array of tables ([[faults]])")
    out: list[Fault] = []
    for i, item in enumerate(items):
        w = f"{where}[{i}]"
        if not isinstance(item, dict):
            raise _err(w, "expected a table")
        kind = item["kind"] if "kind" in item else None
        if kind not in FAULT_KINDS:
            raise _err(f"{w}.kind", f"expected one of {', '.join(FAULT_KINDS)}, got {kind!r}")
        rest = {k: v for k, v in item.items() if k != "kind"}
        out.append(_record(FAULT_KINDS[str(kind)], rest, w))  # type: ignore[arg-type]
    return tuple(out)


def _names(items: object, where: str, known: Registry[object]) -> tuple[str, ...]:
    """Registered names (built-in, plug-in or "module:factory"), checked and loaded once."""
    if not isinstance(items, list) or not items:
        raise _err(where, "expected a non-empty array of names")
    out = []
    for i, v in enumerate(items):
        if not isinstance(v, str):
            raise _err(f"{where}[{i}]", f"expected a name, got {v!r}")
        entry = known.entry(v, f"{where}[{i}]")
        try:
            entry.load()
        except TwinbenchError as exc:
            raise _err(f"{where}[{i}]", str(exc)) from None
        key = entry.name
        if key in out:
            raise _err(f"{where}[{i}]", f"{key} listed twice")
        out.append(key)
    return tuple(out)


def _check_fault_path(data: dict[str, object], path: str, where: str) -> None:
    """A swept ``faults.N.key`` must name a key of the N-th listed fault's kind."""
    _, index, key = path.split(".")
    items = data["faults"] if "faults" in data else []
    if not isinstance(items, list) or int(index) >= len(items) or not isinstance(items[int(index)], dict):
        raise _err(
            where,
            f"sweeps fault {index} but the experiment lists {len(items) if isinstance(items, list) else 0} [[faults]]",
        )
    kind = items[int(index)]["kind"] if "kind" in items[int(index)] else None
    if kind in FAULT_KINDS and key not in {f.name for f in fields(FAULT_KINDS[str(kind)])}:
        raise _err(where, f"fault {index} is a {kind}, which has no {key}")


def runs_detector(a: approaches_mod.Approach, detector_name: str) -> bool:
    """True if approach ``a`` runs detector ``detector_name`` in an experiment: it has a model, and a
    plug-in detector (or a per-tick built-in, e.g. trace-consistency) needs a per-tick approach (the
    lock-step kernel runs the compiled built-ins, :data:`twinbench.detectors.base.DETECTORS`, only)."""
    if not a.uses_twin:
        return False
    entry = detectors_mod.REGISTRY.entry(detector_name)
    return a.code is None or (entry.builtin and detector_name in detectors_mod.DETECTORS)


def _set_path(data: dict[str, object], path: str, value: object) -> dict[str, object]:
    """A deep copy of ``data`` with the dotted ``path`` set (``faults.0.x``: first fault's x)."""
    import copy

    out = copy.deepcopy(data)
    node: object = out
    parts = path.split(".")
    if _is_param_path(path):  # approach_params.NAME.KEY, NAME possibly "package.module:factory"
        parts = [parts[0], ".".join(parts[1:-1]), parts[-1]]
    for p in parts[:-1]:
        if isinstance(node, list):
            node = node[int(p)]
        else:
            assert isinstance(node, dict)
            node = node.setdefault(p, {})
    assert isinstance(node, dict)
    node[parts[-1]] = value
    return out


def resolve(data: dict[str, object], where: str, here: Path, point: tuple[tuple[str, float], ...] = ()) -> Experiment:
    """One experiment from parsed TOML ``data`` (no sweep)."""
    for k, v in data.items():
        if k not in TOP_KEYS:
            raise _err(f"{where}: {k}", f"unknown key (known: {', '.join(TOP_KEYS)})")
        _check_type(f"{where}: {k}", v, TOP_KEYS[k])  # type: ignore[arg-type]
    for k in ("name", "approaches"):
        if k not in data:
            raise _err(f"{where}: {k}", "missing")
    writes.check_name(str(data["name"]), f"{where}: name")
    runs = int(_opt(data, "runs"))  # type: ignore[call-overload]
    if runs < 1:
        raise _err(f"{where}: runs", f"must be >= 1, got {runs}")
    seed = int(_opt(data, "seed"))  # type: ignore[call-overload]
    if seed < 0:
        raise _err(f"{where}: seed", f"must be >= 0, got {seed}")
    semantics = str(_opt(data, "semantics"))
    if semantics not in ("paper", "linear"):
        raise _err(f"{where}: semantics", f"expected 'paper' or 'linear', got {semantics!r}")
    scenario: Scenario | ModelSetup
    if isinstance(data.get("plant"), dict) and "model" in data["plant"]:  # type: ignore[operator]
        scenario = _model_setup(data, where, semantics)
    else:
        scenario = _incubator_scenario(data, where, here, semantics)
    names = _names(data["approaches"], f"{where}: approaches", approaches_mod.REGISTRY)  # type: ignore[arg-type]
    mapping = SEMANTICS_MAP[semantics] if semantics in SEMANTICS_MAP else {}
    names = tuple(mapping[n] if n in mapping else n for n in names)
    params = (
        _approach_params(data["approach_params"], f"{where}: approach_params", names)
        if "approach_params" in data
        else ()
    )
    bound = dict(params)
    _check_fuse_when(scenario.fuse_when, names, f"{where}: mdts.fuse_when")
    _check_sensor_period(scenario, names, f"{where}: sensor.period_s")
    for i, n in enumerate(names):
        w = f"{where}: approaches[{i}]"
        a = approach(n, w).with_params(bound[n], f"{where}: approach_params.{n}") if n in bound else approach(n, w)
        if isinstance(scenario, ModelSetup):
            _check_on_model(a, scenario, w)
        else:
            approaches_mod.check(a, scenario, w)
    dets = (
        _names(data["detectors"], f"{where}: detectors", detectors_mod.REGISTRY)  # type: ignore[arg-type]
        if "detectors" in data
        else ()
    )
    for i, d in enumerate(dets):
        if not any(runs_detector(approach(n), d) for n in names):
            raise _err(
                f"{where}: detectors[{i}]",
                f"no listed approach can run {d} (a plug-in detector runs on "
                "per-tick approaches with a model, not the lock-step UADT/MDTS)",
            )
    for k in ("triggers", "ensemble"):
        if k in data and isinstance(scenario, ModelSetup):
            raise _err(
                f"{where}: {k}",
                f"applies to the incubator's filters only, not to plant model {scenario.plant} "
                "(its VKF, IKF, PKF run with their default thresholds)",
            )
    triggers = None
    if "triggers" in data:
        triggers = _record(TriggerSettings, data["triggers"], f"{where}: triggers")
        if not any(n in TRIGGERED for n in names):
            raise _err(f"{where}: triggers", f"no listed approach is a triggered filter ({', '.join(TRIGGERED)})")
    sampling = None
    if "ensemble" in data:
        sampling = _record(EnsembleSettings, data["ensemble"], f"{where}: ensemble")
        if not any(n in SAMPLING for n in names):
            raise _err(f"{where}: ensemble", f"no listed approach is a sampling filter ({', '.join(SAMPLING)})")
    mode = str(_opt(data, "sweep_mode"))
    if mode not in SWEEP_MODES:
        raise _err(f"{where}: sweep_mode", f"expected 'product' or 'zip', got {mode!r}")
    if dets and not any(approach(n).uses_twin for n in names):
        raise _err(f"{where}: detectors", "no listed approach has a model for a detector to watch")
    return Experiment(
        name=str(data["name"]),
        description=str(_opt(data, "description")),
        scenario=scenario,
        approaches=names,
        detectors=dets,
        runs=runs,
        seed=seed,
        semantics=semantics,
        point=point,
        triggers=triggers,  # type: ignore[arg-type]
        ensemble=sampling,  # type: ignore[arg-type]
        approach_params=params,
    )


def _param_value(where: str, v: object) -> ParamValue:
    """A TOML scalar or an array of numbers, as a plug-in factory's argument."""
    if isinstance(v, bool | int | str):
        return v
    if isinstance(v, float):
        return float(_check_type(where, v, float))  # type: ignore[arg-type]
    if isinstance(v, list):
        return tuple(float(_check_type(f"{where}[{i}]", x, float)) for i, x in enumerate(v))  # type: ignore[arg-type]
    raise _err(where, f"expected a number, a string, a boolean or an array of numbers, got {v!r}")


def _approach_params(
    table: object, where: str, names: tuple[str, ...]
) -> tuple[tuple[str, tuple[tuple[str, ParamValue], ...]], ...]:
    """``[approach_params.NAME]`` tables: NAME a listed approach, each value a factory argument."""
    if not isinstance(table, dict):
        raise _err(where, "expected a table of tables ([approach_params.NAME])")
    out = []
    for key, sub in table.items():
        w = f"{where}.{key}"
        name = approach(key, w).name
        if name not in names:
            raise _err(w, f"{name} is not listed in approaches ({', '.join(names)})")
        if not isinstance(sub, dict):
            raise _err(w, "expected a table of the factory's parameters")
        out.append((name, tuple((k, _param_value(f"{w}.{k}", v)) for k, v in sub.items())))
    return tuple(out)


def expand(data: dict[str, object], where: str, here: Path) -> list[Experiment]:
    """All grid points of an experiment (one when there is no ``[sweep]``), in a fixed order."""
    if "sweep" not in data:
        return [resolve(data, where, here)]
    sweep = data["sweep"]
    assert isinstance(sweep, dict)
    base = {k: v for k, v in data.items() if k != "sweep"}
    keys: list[str] = []
    grids: list[list[float]] = []
    whole: set[str] = set()
    for k, v in sweep.items():
        w = f"{where}: sweep.{k}"
        if k not in SWEEPABLE and not _is_param_path(k):
            raise _err(w, f"not sweepable (sweepable: {', '.join(SWEEPABLE)}, approach_params.NAME.KEY)")
        if not isinstance(v, list) or not v:
            raise _err(w, "expected a non-empty array of values")
        vals = [_check_type(f"{w}[{i}]", x, float) for i, x in enumerate(v)]
        if k.startswith("faults."):
            _check_fault_path(base, k, w)
        if k in WHOLE_SWEEPS:
            for i, x in enumerate(vals):
                if not float(x).is_integer():  # type: ignore[arg-type]
                    raise _err(f"{w}[{i}]", f"expected a whole number, got {x!r}")
        if _is_param_path(k) and all(isinstance(x, int) and not isinstance(x, bool) for x in v):
            whole.add(k)  # a plug-in's whole-number parameter stays an int
        keys.append(k)
        grids.append(vals)  # type: ignore[arg-type]
    zipped = "sweep_mode" in base and base["sweep_mode"] == "zip"
    if zipped:
        for k, g in zip(keys, grids):
            if len(g) != len(grids[0]):
                raise _err(
                    f"{where}: sweep.{k}",
                    f"sweep_mode 'zip' needs arrays of equal length ({len(g)} values, {keys[0]} has {len(grids[0])})",
                )
    out = []
    for combo in zip(*grids) if zipped else itertools.product(*grids):
        d = base
        for k, v in zip(keys, combo):
            value: object = int(v) if k in WHOLE_SWEEPS or (_is_param_path(k) and k in whole) else v
            d = _set_path(d, k, value)
        out.append(resolve(d, where, here, tuple(zip(keys, combo))))
    return out


def _is_param_path(path: str) -> bool:
    """``approach_params.NAME.KEY``: a plug-in factory's parameter, sweepable like any key."""
    parts = path.split(".")
    return len(parts) >= 3 and parts[0] == "approach_params" and all(parts)


def load(path: str | Path) -> list[Experiment]:
    """Read an experiment file; every error is one line naming the file and key path."""
    path = Path(path)
    return expand(read_toml(path, "experiment file"), str(path), path.parent)


def with_overrides(
    exps: list[Experiment], runs: int | None, seed: int | None, fuse_when: str | None = None
) -> list[Experiment]:
    """The experiments with ``--runs`` / ``--seed`` / ``--fuse-when`` from the command line applied
    (``--fuse-when`` checked as ``[mdts] fuse_when``, its error naming the flag)."""
    out = []
    for e in exps:
        e = dataclasses.replace(e, runs=e.runs if runs is None else runs, seed=e.seed if seed is None else seed)
        if fuse_when is not None:
            if fuse_when not in FUSE_WHEN:
                raise TwinbenchError(f"--fuse-when: expected one of {', '.join(FUSE_WHEN)}, got {fuse_when!r}")
            _check_fuse_when(fuse_when, e.approaches, f"{e.name}: --fuse-when")
            e = dataclasses.replace(e, scenario=dataclasses.replace(e.scenario, fuse_when=fuse_when))
        out.append(e)
    return out
