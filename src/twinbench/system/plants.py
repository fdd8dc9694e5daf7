"""The incubator plant: a two-state Newton-cooling model, its parameters, presets and solvers.

States x = [T, Th] (box air and heater temperature, °C); inputs u = [heater, T_room] with
heater in {0, 1} (off/on) and T_room in °C::

    C_air    dT/dt  = G_heater (Th - T) - G_box (T - T_room)              (1)
    C_heater dTh/dt = heater * V * I - G_heater (Th - T)                  (2)

so that dx/dt = A x + B u with

    A = [[-(G_heater + G_box) / C_air,  G_heater / C_air],
         [  G_heater / C_heater,       -G_heater / C_heater]]
    B = [[0,                 G_box / C_air],
         [V * I / C_heater,  0           ]]

Two solvers: forward Euler at a step ``dt`` (x' = x + dt (A x + B u)), and the exact zero-order
hold over a step (x' = Ad x + Bd u, [[Ad, Bd], [0, I]] = exp([[A, B], [0, 0]] dt): :func:`zoh`). All functions take the
run axis first: states have shape (n_runs, 2).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Union

import numpy as np
from scipy.linalg import expm

from twinbench.core import limits, registry
from twinbench.core.arith import incubator_ab
from twinbench.core.errors import TwinbenchError, require_finite, require_non_negative, require_positive
from twinbench.core.textfiles import read_toml

if TYPE_CHECKING:
    import control

    from twinbench.system.model import PlantModel


@dataclass(frozen=True)
class _SixParameters:
    """The six parameters of the two-state incubator model, in this order (SI units in the names):
    their values (:class:`IncubatorParams`) or their standard uncertainties (:class:`ParamUncertainty`)."""

    c_air_j_per_k: float
    """Heat capacity of the box air, J/K."""
    g_box_w_per_k: float
    """Thermal conductance box air -> room, W/K."""
    c_heater_j_per_k: float
    """Heat capacity of the heater, J/K."""
    g_heater_w_per_k: float
    """Thermal conductance heater -> box air, W/K."""
    v_heater_v: float
    """Heater supply voltage, V."""
    i_heater_a: float
    """Heater current when on, A."""

    def as_array(self) -> np.ndarray:
        """The six numbers in field order, shape (6,)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)


@dataclass(frozen=True)
class IncubatorParams(_SixParameters):
    """Physical parameters of the two-state incubator model (SI units in the names)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            require_positive(f"plant parameter {f.name}", getattr(self, f.name))

    @property
    def heater_power_w(self) -> float:
        """P_on = V I, the heater power when on (W)."""
        return self.v_heater_v * self.i_heater_a


@dataclass(frozen=True)
class ParamUncertainty(_SixParameters):
    """Standard uncertainties (1 σ) of the six parameters, same units as :class:`IncubatorParams`."""

    def __post_init__(self) -> None:
        for f in fields(self):
            require_non_negative(f"parameter uncertainty {f.name}", getattr(self, f.name))


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(IncubatorParams))


@dataclass(frozen=True)
class InitialState:
    """Initial box and heater temperature (°C) with standard uncertainties (°C)."""

    t_c: float
    th_c: float
    t_sigma_c: float = 0.0
    th_sigma_c: float = 0.0

    def __post_init__(self) -> None:
        require_finite("initial T", self.t_c)
        require_finite("initial Th", self.th_c)
        require_non_negative("initial T sigma", self.t_sigma_c)
        require_non_negative("initial Th sigma", self.th_sigma_c)


@dataclass(frozen=True)
class PlantPreset:
    """A plant and the digital twin's belief about it.

    ``truth`` drives the simulated physical plant; ``twin`` and ``twin_sigma`` are the digital
    twin's parameter estimates and their standard uncertainties. ``shared_initial_object`` records a
    quirk of the paper's reference code (see :func:`paper`).
    """

    name: str
    source: str
    truth: IncubatorParams
    truth_initial: InitialState
    twin: IncubatorParams
    twin_sigma: ParamUncertainty
    twin_initial: InitialState
    t_room_c: float
    solver_step_s: float
    duration_s: float
    control_period_s: float
    lower_c: float
    upper_c: float
    shared_initial_object: bool = False

    def __post_init__(self) -> None:
        require_finite("t_room_c", self.t_room_c)
        require_positive("solver_step_s", self.solver_step_s)
        require_positive("duration_s", self.duration_s)
        require_positive("control_period_s", self.control_period_s)
        require_finite("lower_c", self.lower_c)
        require_finite("upper_c", self.upper_c)
        limits.check_steps_per_tick(self.control_period_s, self.solver_step_s)
        if not self.lower_c < self.upper_c:
            raise TwinbenchError(f"controller band lower_c={self.lower_c} must be below upper_c={self.upper_c}")
        steps = self.control_period_s / self.solver_step_s
        if abs(steps - round(steps)) > 1e-9 * steps:
            raise TwinbenchError(
                f"control_period_s={self.control_period_s} is not a whole number of solver_step_s={self.solver_step_s}"
            )


@dataclass(frozen=True)
class CalibratedPreset(PlantPreset):
    """A preset whose twin uncertainty was measured (``twinbench calibrate``): beside the parameter
    σ's (``twin_sigma``) their correlations, so Σ_θ = D R D with D = diag(σ), and the model's
    process noise. A plain :class:`PlantPreset` is the special case R = I, no process noise; the
    subclass keeps every existing preset's records (and results files) as they were."""

    twin_correlation: tuple[tuple[float, ...], ...] = ()
    """R, (6, 6) in :data:`PARAM_NAMES` order, symmetric, unit diagonal, positive semi-definite."""
    process_noise_t_c2: float = 0.0
    """Additive process noise on T, °C² per control period (white: variance ∝ time)."""
    process_noise_th_c2: float = 0.0
    """Additive process noise on Th, °C² per control period."""
    reading_noise_c2: float | None = None
    """The averaged reading's noise variance R, °C², as calibrated (the Kalman filter's ML fit);
    None: not calibrated (replay then uses the sensor's σ_y)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        require_non_negative("process_noise_t_c2", self.process_noise_t_c2)
        require_non_negative("process_noise_th_c2", self.process_noise_th_c2)
        if self.reading_noise_c2 is not None:
            require_positive("reading_noise_c2", self.reading_noise_c2)
        r = np.array(self.twin_correlation, dtype=float)
        n = len(PARAM_NAMES)
        if r.shape != (n, n) or not np.all(np.isfinite(r)):
            raise TwinbenchError(f"twin_correlation: expected a finite {n}x{n} matrix, got shape {r.shape}")
        if not np.allclose(r, r.T, atol=1e-9) or not np.allclose(np.diag(r), 1.0, atol=1e-9):
            raise TwinbenchError("twin_correlation: must be symmetric with unit diagonal")
        if np.any(np.abs(r) > 1.0 + 1e-9) or np.linalg.eigvalsh(0.5 * (r + r.T)).min() < -1e-9:
            raise TwinbenchError(
                "twin_correlation: not a correlation matrix (entries beyond ±1 or not positive semi-definite)"
            )

    @property
    def twin_cov(self) -> np.ndarray:
        """Σ_θ = D R D, (6, 6), in the units of :class:`IncubatorParams` squared."""
        d = self.twin_sigma.as_array()
        return np.array(self.twin_correlation, dtype=float) * np.outer(d, d)


RELIABILITY_LIMIT_C = 0.3
"""The incubator twin's reliability limit (°C): MDTS resets its twin when σ_T exceeds it. Paper
Sec. 5.1: "the maximum we defined for its reliability, i.e. 0.3 in this experiment". The one
default of every incubator scenario, experiment file and replay."""

HEATER_RELIABILITY_LIMIT_C = 1.0
"""MDTS-R's reliability limit on the twin's heater temperature σ_Th (°C), twinbench's choice: a σ_Th
of 1 °C alone grows σ_T by about G_heater/C_air · 3 s · 1 °C ≈ 0.13 °C in a 3 s tick, under half of
:data:`RELIABILITY_LIMIT_C`, so a twin within both limits lasts more than a tick between resets. The
paper asks for a limit per output (Sec. 4.1) and names none for the heater."""


def paper() -> PlantPreset:
    """The paper's synthetic incubator.

    Source: atenearesearchgroup/uncertainty-mitigation-dts (Java reference of the paper),
    ``models/PerfectPlantModel.java`` (truth: C_air 20.0, G_box 0.74, C_heater 243.46,
    G_heater 0.87, V 12.0, I 10.45), ``models/UncertainPlantModel.java`` (twin: 20.01±0.006,
    0.76±0.015, 243.40±0.035, 0.91±0.04, 12.01±0.005, 10.46±0.005), ``SimulationConstants.java``
    (1 ms step, 2500 s, 3 s control period) and ``ControllerModel*.java`` (desired 45 ± 10 °C,
    so on at 35, off at 55). T_room = 21 °C exact.

    Quirk reproduced: the reference initialises both states with the C_air *object*
    (``setT(CAir); setTHeater(CAir)``), so T(0) = Th(0) = 20.0 (truth) and 20.01±0.006 (twin),
    and at the very first step ``Th.minus(T)`` hits UReal's ``r == this`` rule and has σ = 0.
    ``shared_initial_object=True`` asks the paper kernel to do the same.
    """
    return PlantPreset(
        name="paper",
        source="atenearesearchgroup/uncertainty-mitigation-dts, models/*PlantModel.java",
        truth=IncubatorParams(20.0, 0.74, 243.46, 0.87, 12.0, 10.45),
        truth_initial=InitialState(20.0, 20.0),
        twin=IncubatorParams(20.01, 0.76, 243.40, 0.91, 12.01, 10.46),
        twin_sigma=ParamUncertainty(0.006, 0.015, 0.035, 0.04, 0.005, 0.005),
        twin_initial=InitialState(20.01, 20.01, 0.006, 0.006),
        t_room_c=21.0,
        solver_step_s=0.001,
        duration_s=2500.0,
        control_period_s=3.0,
        lower_c=35.0,
        upper_c=55.0,
        shared_initial_object=True,
    )


def incubator() -> PlantPreset:
    """The real incubator's four-parameter model, recalibrated on 2023-06-05.

    Source: INTO-CPS-Association/example_digital-twin_incubator,
    software/incubator/models/plant_models/ (four-parameter model): C_air 267.55929458,
    G_box 0.5763498, C_heater 329.25376821, G_heater 1.67053237, V 12.15579391, I 1.53551347.

    The twin's σ's are a choice made here, not data: 1 % of each value for the thermal
    parameters (calibration residual of that order, see the upstream calibration notes) and
    0.1 % for V and I (multimeter class). The data-calibration work replaces them with fitted ones.
    The controller band 35–40 °C (desired 35, bounds as in the 2021 lid-opening run) and T_room
    21 °C are also choices. Control period 3 s (upstream controller), Euler step 10 ms.
    """
    truth = IncubatorParams(267.55929458, 0.5763498, 329.25376821, 1.67053237, 12.15579391, 1.53551347)
    rel = np.array([0.01, 0.01, 0.01, 0.01, 0.001, 0.001])
    return PlantPreset(
        name="incubator",
        source="INTO-CPS-Association/example_digital-twin_incubator, four-parameter model (2023-06-05)",
        truth=truth,
        truth_initial=InitialState(21.0, 21.0),
        twin=truth,
        twin_sigma=ParamUncertainty(*(rel * truth.as_array()).tolist()),
        twin_initial=InitialState(21.0, 21.0, 0.1, 0.1),
        t_room_c=21.0,
        solver_step_s=0.01,
        duration_s=2500.0,
        control_period_s=3.0,
        lower_c=35.0,
        upper_c=40.0,
    )


def incubator_2021() -> PlantPreset:
    """The incubator as it was in 2020–2021 (the lid-opening and 2020 recordings): a ~125 W heater.

    Source: the four-parameter values in the README of upstream's
    ``datasets/20210122_lid_opening_kalman`` (INTO-CPS-Association/example_digital-twin_incubator:
    C_air 177.62927865, G_box 0.77307655, C_heater 239.61236331, G_heater 2.31872819, fitted
    upstream on ``exp2_ht20_hg30.csv``) with the heater constants of that era, V = 12.0 V,
    I = 10.45 A (as in the paper's reference, :func:`paper`). The 2023 values (:func:`incubator`,
    P_on = 18.7 W) do not describe these runs: open loop over the first 650 s of the lid run they
    are off by 8.5 °C RMS, these by 0.23 °C. σ's: the same choice as :func:`incubator` (1 % thermal,
    0.1 % V and I); everything else is that preset's.
    """
    inc = incubator()
    p = IncubatorParams(177.62927865, 0.77307655, 239.61236331, 2.31872819, 12.0, 10.45)
    rel = np.array([0.01, 0.01, 0.01, 0.01, 0.001, 0.001])
    return dataclasses.replace(
        inc,
        name="incubator-2021",
        source="INTO-CPS-Association/example_digital-twin_incubator, datasets/20210122_lid_opening_kalman/README.md "
        "(four-parameter model), V = 12.0 V, I = 10.45 A",
        truth=p,
        twin=p,
        twin_sigma=ParamUncertainty(*(rel * p.as_array()).tolist()),
    )


CALIBRATION_2020_FILES = (
    "20200917_calibration_fan_12v/random_on_off_sequences.csv",
    "20200917_calibration_fan_12v/random_on_off_sequences_1.csv",
    "20200917_calibration_fan_12v/random_on_off_sequences_2.csv",
    "20200917_calibration_fan_12v/ramp_up_cool_down.csv",
    "20200918_calibration_fan_24V/semi_random_movement.csv",
    "20201221_controller_tunning/exp1_ht3_hg2.csv",
    "20201221_controller_tunning/exp2_ht20_hg30.csv",
)
"""The recordings :func:`incubator_2020_calibrated` is fitted on (under ``../shared/data/incubator/``):
every 2020 recording with a room sensor; not the January 2021 lid run (the run replay reports), not
the 2020 uniformity runs (no room sensor)."""


def incubator_2020_calibrated() -> CalibratedPreset:
    """The 2020–2021 incubator calibrated on its 2020 recordings, with covariance and process noise.

    Source: ``twinbench calibrate --method kalman`` on :data:`CALIBRATION_2020_FILES` (maximum
    likelihood of the model's Kalman filter within physical bounds, ``studies/calibration.py``
    ``calibrate_ml``; V = 12.0 V, I = 10.45 A fixed as in :func:`incubator_2021`). Fitted:
    C_air 355 ± 41 J/K, G_box 0.834 ± 0.010 W/K, C_heater 128 ± 34 J/K, G_heater 1.89 ± 0.29 W/K
    (C_air, C_heater, G_heater correlated at |ρ| ≥ 0.98), process noise q_T ≈ 0 (at its 1e-9 floor),
    q_Th = 0.054 °C² per 3 s, reading noise (0.017 °C)²; no parameter at a bound.
    ``tests/test_calibration_ml.py`` refits it and compares. Everything else is :func:`incubator_2021`'s.
    """
    p = IncubatorParams(355.35282865167255, 0.8338666342736543, 127.55032597289853, 1.8944121063376471, 12.0, 10.45)
    sigma = ParamUncertainty(
        40.732517459785576, 0.010053683207227498, 34.13165053431773, 0.2915192289224206, 0.012, 0.01045
    )
    r4 = (
        (1.0, -0.028774122827044113, -0.9955492843870266, -0.9841566796618402),
        (-0.028774122827044113, 1.0, 0.006227421754220244, -0.019174948026402187),
        (-0.9955492843870266, 0.006227421754220244, 1.0, 0.9958787784225243),
        (-0.9841566796618402, -0.019174948026402187, 0.9958787784225243, 1.0),
    )
    corr = tuple(tuple(row) + (0.0, 0.0) for row in r4) + ((0.0,) * 4 + (1.0, 0.0), (0.0,) * 5 + (1.0,))
    base = incubator_2021()
    fields_ = {f.name: getattr(base, f.name) for f in fields(base)}
    fields_.update(
        name="incubator-2020-calibrated",
        source="twinbench calibrate --method kalman " + " ".join(CALIBRATION_2020_FILES),
        truth=p,
        twin=p,
        twin_sigma=sigma,
    )
    return CalibratedPreset(
        **fields_,
        twin_correlation=corr,
        process_noise_t_c2=1.0000000424906845e-09,
        process_noise_th_c2=0.053911423991754734,
        reading_noise_c2=0.00028927380403429313,
    )


PRESETS = {
    "paper": paper,
    "incubator": incubator,
    "incubator-2021": incubator_2021,
    "incubator-2020-calibrated": incubator_2020_calibrated,
}
"""Named presets: name -> factory. Each factory's docstring gives the source of its numbers."""


MODELS = {
    "water-tank": "twinbench.system.tanks:water_tank",
    "three-tank": "twinbench.system.tanks:three_tank",
    "dts200": "twinbench.system.tanks:dts200",
}
"""Built-in plant models of the generic protocol (:mod:`twinbench.system.model`): name -> factory."""
MODEL_DESCRIPTIONS = {
    "water-tank": "INTO-CPS single water tank: level (m) kept in 1-2 m by an on/off drain valve; linear",
    "three-tank": "three tanks in series (DTS200-type), Torricelli outflows; pump on/off keeps h1 in 0.40-0.50 m; nonlinear",
    "dts200": "DTS200 three-tank: pumps on tanks 1 and 3, three level sensors, h1 and h3 controlled; nonlinear",
}
"""One line each, here so listing the plants imports (and compiles) none of them."""

AnyPlant = Union[PlantPreset, "PlantModel"]


def _plugin(obj: object, name: str, origin: str) -> AnyPlant:
    """A plug-in plant: a :class:`PlantPreset` (the incubator's model) or a
    :class:`~twinbench.system.model.PlantModel`, or a factory of no arguments returning one."""
    from twinbench.system.model import PlantModel

    what = registry.plugin_what("plant preset", name, origin)
    value = obj if isinstance(obj, (PlantPreset, PlantModel)) else registry.call_factory(obj, (), what)
    if not isinstance(value, (PlantPreset, PlantModel)):
        raise TwinbenchError(
            f"{what}: expected a twinbench.system.plants.PlantPreset or a twinbench.system.model.PlantModel, "
            f"got {type(value).__name__}"
        )
    return value


def _builtins() -> dict[str, registry.Entry[AnyPlant]]:
    out: dict[str, registry.Entry[AnyPlant]] = {
        k: registry.Entry(k, registry.first_doc_line(f, k), registry.BUILT_IN, f) for k, f in PRESETS.items()
    }
    for k, spec in MODELS.items():
        out[k] = registry.Entry(
            k,
            MODEL_DESCRIPTIONS[k],
            registry.BUILT_IN,
            (lambda spec=spec, k=k: registry.import_object(spec, f"plant {k}")()),
            spec,
        )
    return out


REGISTRY: registry.Registry[AnyPlant] = registry.track(registry.Registry("plant preset", _builtins, _plugin))
"""Built-in presets (:data:`PRESETS`), plant models (:data:`MODELS`) and plug-ins (group ``twinbench.plants``)."""


def plant_model(name: str, where: str = "") -> PlantModel:
    """The plant model called ``name`` (built-in, plug-in or "module:factory"); one-line errors.

    An incubator preset's name (``paper``, ``incubator``, ...; a plug-in preset too) gives the
    incubator model with that preset's numbers (:func:`twinbench.system.incubator_model.from_preset`)."""
    from twinbench.system.model import PlantModel

    value = REGISTRY.get(name, where)
    if isinstance(value, PlantPreset):  # a preset is a parameter set of the incubator model
        from twinbench.system.incubator_model import from_preset

        return from_preset(value, reliability_limit_c=RELIABILITY_LIMIT_C)
    if not isinstance(value, PlantModel):  # pragma: no cover - the registry admits these two only
        raise TwinbenchError(f"{where}: plant {name!r} is neither a preset nor a plant model")
    return value


PRESET_FILE_KEYS: dict[str, object] = {
    "name": str,
    "source": str,
    "t_room_c": float,
    "solver_step_s": float,
    "duration_s": float,
    "control_period_s": float,
    "lower_c": float,
    "upper_c": float,
    "shared_initial_object": bool,
    "truth": IncubatorParams,
    "truth_initial": InitialState,
    "twin": IncubatorParams,
    "twin_sigma": ParamUncertainty,
    "twin_initial": InitialState,
}
"""Keys of a preset file (TOML): scalars at the top level, one table per record."""
CALIBRATED_FILE_KEYS: tuple[str, ...] = ("twin_correlation", "process_noise", "reading_noise")
"""Optional tables of a calibrated preset file (:class:`CalibratedPreset`): ``[twin_correlation]`` one
row per parameter (``c_air_j_per_k = [1.0, ...]``, :data:`PARAM_NAMES` order), ``[process_noise]``
``t_c2`` and ``th_c2`` (°C² per control period), ``[reading_noise]`` ``r_c2`` (°C²). A file
without them is a plain preset."""


def _record(cls: type, table: object, where: str) -> object:
    if not isinstance(table, dict):
        raise TwinbenchError(f"{where}: expected a table")
    names = [f.name for f in fields(cls)]
    for k in table:
        if k not in names:
            raise TwinbenchError(f"{where}.{k}: unknown key (known: {', '.join(names)})")
    required = [f.name for f in fields(cls) if f.default is MISSING]
    for k in required:
        if k not in table:
            raise TwinbenchError(f"{where}.{k}: missing")
    values = {}
    for k, v in table.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TwinbenchError(f"{where}.{k}: expected a number, got {v!r}")
        values[k] = float(v)
    try:
        return cls(**values)
    except TwinbenchError as exc:
        raise TwinbenchError(f"{where}: {exc}") from None


def load_preset_file(path: str | Path) -> PlantPreset:
    """A preset from a TOML file (the format :func:`dump_preset_file` writes); errors name file and key."""
    path = Path(path)
    data = read_toml(path, "preset file")
    for k in data:
        if k not in PRESET_FILE_KEYS and k not in CALIBRATED_FILE_KEYS:
            raise TwinbenchError(
                f"{path}: {k}: unknown key (known: {', '.join((*PRESET_FILE_KEYS, *CALIBRATED_FILE_KEYS))})"
            )
    values: dict[str, object] = {}
    for k, kind in PRESET_FILE_KEYS.items():
        if k not in data:
            if k in ("shared_initial_object", "source"):
                continue
            raise TwinbenchError(f"{path}: {k}: missing")
        v = data[k]
        if kind is str:
            if not isinstance(v, str):
                raise TwinbenchError(f"{path}: {k}: expected a string, got {v!r}")
            values[k] = v
        elif kind is bool:
            if not isinstance(v, bool):
                raise TwinbenchError(f"{path}: {k}: expected true or false, got {v!r}")
            values[k] = v
        elif kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TwinbenchError(f"{path}: {k}: expected a number, got {v!r}")
            values[k] = float(v)
        else:
            values[k] = _record(kind, v, f"{path}: {k}")  # type: ignore[arg-type]
    values.setdefault("source", str(path))
    if any(k in data for k in CALIBRATED_FILE_KEYS):
        values.update(_calibrated_tables(data, path))
    try:
        if any(k in data for k in CALIBRATED_FILE_KEYS):
            return CalibratedPreset(**values)  # type: ignore[arg-type]
        return PlantPreset(**values)  # type: ignore[arg-type]
    except TwinbenchError as exc:
        raise TwinbenchError(f"{path}: {exc}") from None


def _calibrated_tables(data: dict[str, object], path: Path) -> dict[str, object]:
    """The :class:`CalibratedPreset` fields of a preset file's optional tables; errors name file and key."""
    out: dict[str, object] = {}
    n = len(PARAM_NAMES)
    corr = data.get("twin_correlation")
    if corr is None:
        out["twin_correlation"] = tuple(tuple(1.0 if i == j else 0.0 for j in range(n)) for i in range(n))
    else:
        if not isinstance(corr, dict):
            raise TwinbenchError(f"{path}: twin_correlation: expected a table")
        for k in corr:
            if k not in PARAM_NAMES:
                raise TwinbenchError(f"{path}: twin_correlation.{k}: unknown key (known: {', '.join(PARAM_NAMES)})")
        rows = []
        for k in PARAM_NAMES:
            row = corr.get(k)
            if row is None:
                raise TwinbenchError(f"{path}: twin_correlation.{k}: missing")
            if (
                not isinstance(row, list)
                or len(row) != n
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in row)
            ):
                raise TwinbenchError(f"{path}: twin_correlation.{k}: expected a list of {n} numbers, got {row!r}")
            rows.append(tuple(float(v) for v in row))
        out["twin_correlation"] = tuple(rows)
    noise = data.get("process_noise", {})
    if not isinstance(noise, dict):
        raise TwinbenchError(f"{path}: process_noise: expected a table")
    for k, v in noise.items():
        if k not in ("t_c2", "th_c2"):
            raise TwinbenchError(f"{path}: process_noise.{k}: unknown key (known: t_c2, th_c2)")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TwinbenchError(f"{path}: process_noise.{k}: expected a number, got {v!r}")
    out["process_noise_t_c2"] = float(noise.get("t_c2", 0.0))
    out["process_noise_th_c2"] = float(noise.get("th_c2", 0.0))
    reading = data.get("reading_noise", {})
    if not isinstance(reading, dict):
        raise TwinbenchError(f"{path}: reading_noise: expected a table")
    for k, v in reading.items():
        if k != "r_c2":
            raise TwinbenchError(f"{path}: reading_noise.{k}: unknown key (known: r_c2)")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TwinbenchError(f"{path}: reading_noise.{k}: expected a number, got {v!r}")
    out["reading_noise_c2"] = float(reading["r_c2"]) if "r_c2" in reading else None
    return out


def dump_preset_file(p: PlantPreset) -> str:
    """The TOML text of a preset (read back by :func:`load_preset_file`)."""
    lines = []
    for k in ("name", "source"):
        lines.append(f"{k} = {json.dumps(getattr(p, k))}")
    for k in ("t_room_c", "solver_step_s", "duration_s", "control_period_s", "lower_c", "upper_c"):
        lines.append(f"{k} = {float(getattr(p, k))!r}")
    lines.append(f"shared_initial_object = {'true' if p.shared_initial_object else 'false'}")
    for k in ("truth", "truth_initial", "twin", "twin_sigma", "twin_initial"):
        rec = getattr(p, k)
        lines.append(f"\n[{k}]")
        for f in fields(rec):
            lines.append(f"{f.name} = {float(getattr(rec, f.name))!r}")
    if isinstance(p, CalibratedPreset):
        lines.append("\n[twin_correlation]")
        for name, row in zip(PARAM_NAMES, p.twin_correlation):
            lines.append(f"{name} = [{', '.join(repr(float(v)) for v in row)}]")
        lines.append("\n[process_noise]")
        lines.append(f"t_c2 = {float(p.process_noise_t_c2)!r}")
        lines.append(f"th_c2 = {float(p.process_noise_th_c2)!r}")
        if p.reading_noise_c2 is not None:
            lines.append("\n[reading_noise]")
            lines.append(f"r_c2 = {float(p.reading_noise_c2)!r}")
    return "\n".join(lines) + "\n"


def preset(name: str) -> PlantPreset:
    """The preset called ``name`` (built-in, plug-in or "module:factory"), or read from ``name`` if
    it ends in ``.toml``; one-line errors."""
    if name.endswith(".toml"):
        return load_preset_file(name)
    value = REGISTRY.get(name)
    if not isinstance(value, PlantPreset):
        raise TwinbenchError(
            f"plant {name!r} is a generic plant model ({value.description}): the incubator engines need an "
            "incubator preset; run it with 'twinbench reproduce plants --plants NAME'"
        )
    return value


def continuous_matrices(p: IncubatorParams) -> tuple[np.ndarray, np.ndarray]:
    """A (2, 2) and B (2, 2) of dx/dt = A x + B u, u = [heater, T_room]; equations (1)-(2).

    The entries are :func:`twinbench.core.arith.incubator_ab` (the one definition).
    """
    a00, a01, a10, a11, b01, b10 = incubator_ab.py_func(
        p.c_air_j_per_k, p.g_box_w_per_k, p.c_heater_j_per_k, p.g_heater_w_per_k, p.heater_power_w
    )
    return np.array([[a00, a01], [a10, a11]]), np.array([[0.0, b01], [b10, 0.0]])


def augmented_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """M = [[A, B], [0, 0]] ((nx + nu) × (nx + nu)): exp(M Δ) = [[Ad, Bd], [0, I]] is the ZOH (Z1)."""
    nx, nu = a.shape[0], b.shape[1]
    m = np.zeros((nx + nu, nx + nu))
    m[:nx, :nx] = a
    m[:nx, nx:] = b
    return m


def zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of dx/dt = A x + B u over ``dt_s`` (any nx, nu)::

        [[Ad, Bd], [0, I]] = exp([[A, B], [0, 0]] Δ)                                      (Z1)

    by ``scipy.linalg.expm``: the one ZOH of a single model (``control.c2d`` computes the same
    matrices, bit for bit; tests/test_plants.py).
    """
    nx = a.shape[0]
    e = expm(augmented_matrix(a, b) * dt_s)
    return e[:nx, :nx], e[:nx, nx:]


def continuous_derivatives(p: IncubatorParams) -> tuple[np.ndarray, np.ndarray]:
    """∂A/∂θ_i and ∂B/∂θ_i of equations (1)-(2), each (6, 2, 2), θ in :data:`PARAM_NAMES` order.

    ∂/∂C_air scales row 0 of A and B by -1/C_air, ∂/∂C_heater row 1 by -1/C_heater, and G_box,
    G_heater, V, I enter linearly.
    """
    ca, gb, ch, gh, v, i = p.as_array()
    a, b = continuous_matrices(p)
    da = np.zeros((6, 2, 2))
    db = np.zeros((6, 2, 2))
    da[0, 0] = -a[0] / ca
    db[0, 0] = -b[0] / ca
    da[1] = [[-1.0 / ca, 0.0], [0.0, 0.0]]
    db[1] = [[0.0, 1.0 / ca], [0.0, 0.0]]
    da[2, 1] = -a[1] / ch
    db[2, 1] = -b[1] / ch
    da[3] = [[-1.0 / ca, 1.0 / ca], [1.0 / ch, -1.0 / ch]]
    db[4] = [[0.0, 0.0], [i / ch, 0.0]]
    db[5] = [[0.0, 0.0], [v / ch, 0.0]]
    return da, db


def state_space(p: IncubatorParams) -> control.StateSpace:
    """The plant as a python-control system with named signals (inputs heater, T_room)."""
    import control  # imported here: it imports matplotlib.pyplot (seconds at start-up)

    a, b = continuous_matrices(p)
    return control.ss(
        a,
        b,
        np.eye(2),
        np.zeros((2, 2)),
        inputs=["heater", "T_room"],
        outputs=["T", "Th"],
        states=["T", "Th"],
        name="incubator",
    )


def zoh_matrices(p: IncubatorParams, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of equations (1)-(2) over ``dt_s``: (Ad, Bd) of (Z1)."""
    require_positive("dt_s", dt_s)
    a, b = continuous_matrices(p)
    return zoh(a, b, dt_s)


def euler_matrices(p: IncubatorParams, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One forward-Euler step as a linear map: (I + A dt, B dt)."""
    a, b = continuous_matrices(p)
    return np.eye(2) + a * dt_s, b * dt_s


def step(x: np.ndarray, u: np.ndarray, ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
    """x' = Ad x + Bd u for a batch: x (n, 2), u (n, 2) -> (n, 2)."""
    return x @ ad.T + u @ bd.T


def simulate(x0: np.ndarray, heater: np.ndarray, t_room_c: float, ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
    """Open-loop trajectory for a batch: x0 (n, 2), heater (n_steps,) or (n, n_steps) in {0,1}.

    Returns the states after each step, shape (n, n_steps, 2).
    """
    x = np.atleast_2d(np.asarray(x0, dtype=float))
    h = np.broadcast_to(np.asarray(heater, dtype=float), (x.shape[0], np.shape(heater)[-1]))
    out = np.empty((x.shape[0], h.shape[1], 2))
    for k in range(h.shape[1]):
        u = np.stack([h[:, k], np.full(x.shape[0], t_room_c)], axis=1)
        x = step(x, u, ad, bd)
        out[:, k] = x
    return out
