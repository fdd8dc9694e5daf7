"""The approaches compared: what each one perceives, with which σ, and which controller it feeds.

The paper's five (Sec. 4.1–4.2): ground truth, physical twin, uncertainty-aware physical twin,
uncertainty-aware digital twin and the mitigated digital twin system, the model-based classical
controller DT of Fig. 7 (:mod:`twinbench.estimators.crisp_twin`), then the Kalman baselines
and the linear twins. Each is a record; the paper-semantics ones run on the lock-step kernel
(:mod:`twinbench.engines.lockstep`, which reads ``code``), the others are per-tick estimators
(:mod:`twinbench.estimators.base`) built by ``factory`` and run by :func:`twinbench.engines.harness.run_tick`.

:data:`REGISTRY` holds the built-ins (:data:`APPROACHES`) and plug-ins: entry points of the group
``twinbench.estimators`` and ``"package.module:factory"`` strings (:mod:`twinbench.core.registry`). A
plug-in names either a factory ``f(scenario) -> TickEstimator`` (its docstring's first line is the
description) or an :class:`Approach` record with ``code=None`` and a ``factory``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from twinbench.core import registry
from twinbench.core.errors import TwinbenchError
from twinbench.engines import lockstep

if TYPE_CHECKING:
    from twinbench.estimators.base import TickEstimator
    from twinbench.system.model import PlantModel
    from twinbench.system.scenario import Scenario

Factory = Callable[..., "TickEstimator"]
"""``f(scenario, **params)``: builds a per-tick estimator (``params``: :attr:`Approach.params`)."""
ParamValue = bool | int | float | str | tuple[float, ...]
"""A value of a plug-in factory's parameter in an experiment file (TOML scalars, arrays of numbers)."""


@dataclass(frozen=True)
class Approach:
    """One approach: how the perceived temperature T ± σ is formed and how it is used."""

    name: str
    """Registered name: the label in every results file (``approach`` column)."""
    description: str
    """One line for ``twinbench list``."""
    assumes: str
    """What the approach takes for granted (the README's "assumes" column)."""
    code: int | None
    """Lock-step kernel code (paper semantics); None for a per-tick estimator."""
    uncertainty_aware: bool
    """True: the uncertainty-aware controller (P(T ≤ lower) ≥ c ...); False: the classical one.
    For a per-tick estimator the estimator's own ``uncertainty_aware`` decides in the loop."""
    uses_reading: bool
    """True: the approach looks at the sensor (σ_reading is reported for it)."""
    uses_twin: bool
    """True: it has a model whose prediction a detector can watch."""
    factory: str | Factory | None = None
    """Builds the per-tick estimator from a scenario: a ``"module:function"`` string (imported
    lazily) or, for a plug-in, the function itself; None for a lock-step approach."""
    origin: str = registry.BUILT_IN
    """``"built-in"``, or how the plug-in was found (entry point / "module:factory" string)."""
    model_factory: str | Callable[[PlantModel], TickEstimator] | None = None
    """Builds the per-tick estimator for a generic plant model (:mod:`twinbench.system.model`:
    water-tank, three-tank, plug-in plants); None: the approach is written for the incubator only.
    A lock-step approach (``code``) runs on every plant through :mod:`twinbench.engines.model_loop`."""
    params: tuple[tuple[str, ParamValue], ...] = ()
    """Keyword arguments of a plug-in's factory, ``factory(scenario, **dict(params))``: an
    experiment file's ``[approach_params.NAME]`` (:meth:`with_params`); for the built-in Kalman
    filters only :data:`NOISE_SCALES` (empty by default: today's settings)."""

    @property
    def builtin(self) -> bool:
        return self.origin == registry.BUILT_IN

    def with_params(self, params: tuple[tuple[str, ParamValue], ...], where: str = "") -> Approach:
        """This plug-in with its factory's keyword arguments set (checked against the factory's
        signature: a one-line error naming an unknown or missing one); a built-in takes only its
        :func:`builtin_params` (the Kalman filters' ``q_scale``, ``r_scale``: numbers > 0)."""
        if not params:
            return self
        import inspect

        if self.builtin:
            takes = builtin_params(self)
            unknown = [k for k, _ in params if k not in takes]
            if unknown:
                also = f"; it takes {', '.join(takes)}" if takes else ""
                raise TwinbenchError(
                    f"{where}: {self.name} is built in and takes no factory parameters {', '.join(unknown)} "
                    f"(its settings are [mdts], [triggers] and [ensemble]){also}; other approach_params are "
                    "for plug-in approaches"
                )
            bad = [k for k, v in params if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0]
            if bad:
                raise TwinbenchError(f"{where}: {self.name} {bad[0]} must be a number > 0")
            return dataclasses.replace(self, params=tuple((k, float(v)) for k, v in params))  # type: ignore[arg-type]

        what = registry.plugin_what("approach", self.name, self.origin)
        for label, fac in (("factory", self.factory), ("model_factory", self.model_factory)):
            if fac is None:
                continue
            fn = registry.import_object(fac, what) if isinstance(fac, str) else fac
            try:
                inspect.signature(fn).bind(None, **dict(params))  # type: ignore[arg-type]
            except TypeError as exc:
                raise TwinbenchError(f"{where}: {what} {label} does not take these parameters: {exc}") from None
            except ValueError:  # no signature (a builtin or C function): the call will tell
                pass
        return dataclasses.replace(self, params=tuple(params))

    def applies_to_models(self) -> bool:
        """True if the approach runs on generic plant models (a paper code or a ``model_factory``)."""
        return self.code is not None or self.model_factory is not None

    def make_model_estimator(self, model: PlantModel) -> TickEstimator:
        """The per-tick estimator of this approach for a plant model, or a one-line error saying it
        does not apply (a plug-in's checked and wrapped)."""
        from twinbench.estimators.base import PluginEstimator, check_estimator

        if self.model_factory is None:
            raise TwinbenchError(
                f"approach {self.name} does not apply to plant {model.name}: it is written for the incubator's "
                "model (applicable: GT, PT, UAPT, UADT, MDTS, UADT-L, MDTS-L, EKF, UKF, VKF, IKF, PKF)"
            )
        if self.builtin:
            assert isinstance(self.model_factory, str)
            if self.params:
                raise TwinbenchError(
                    f"approach {self.name}: its parameters ({', '.join(k for k, _ in self.params)}) apply to "
                    f"the incubator only, not to plant {model.name}"
                )
            return registry.import_object(self.model_factory, f"approach {self.name}")(model)  # type: ignore[operator, no-any-return]
        what = registry.plugin_what("approach", self.name, self.origin)
        factory = (
            registry.import_object(self.model_factory, what)
            if isinstance(self.model_factory, str)
            else self.model_factory
        )
        est = check_estimator(registry.call_factory(factory, (model,), what, self.params), what)
        return PluginEstimator(self.name, est, what)  # type: ignore[return-value]

    def make_estimator(self, scenario: Scenario) -> TickEstimator:
        """The per-tick estimator of this approach for ``scenario`` (a plug-in's checked and wrapped)."""
        from twinbench.estimators.base import PluginEstimator, check_estimator

        if self.factory is None and self.model_factory is not None:
            # Written against the plant-model protocol only: the incubator is such a plant too.
            from twinbench.system.incubator_model import from_scenario

            return self.make_model_estimator(from_scenario(scenario))
        if self.factory is None:
            raise TwinbenchError(f"approach {self.name} is not a per-tick estimator")
        if self.builtin:
            assert isinstance(self.factory, str)
            made = registry.import_object(self.factory, f"approach {self.name}")
            return made(scenario, **dict(self.params))  # type: ignore[operator, no-any-return]
        what = registry.plugin_what("approach", self.name, self.origin)
        factory = registry.import_object(self.factory, what) if isinstance(self.factory, str) else self.factory
        est = check_estimator(registry.call_factory(factory, (scenario,), what, self.params), what)
        return PluginEstimator(self.name, est, what)  # type: ignore[return-value]


NOISE_SCALES: tuple[str, ...] = ("q_scale", "r_scale")
"""The keyword parameters of the built-in Kalman filters' incubator factories (KF, BKF, EKF, UKF,
BUKF): Q and R multiplied (:class:`twinbench.baselines.model.KFConfig`); ``twinbench tune`` sets them."""
NOISE_SCALED: frozenset[str] = frozenset({"KF", "BKF", "EKF", "UKF", "BUKF"})


def builtin_params(a: Approach) -> tuple[str, ...]:
    """The ``[approach_params.NAME]`` keys a built-in approach takes (none for most)."""
    return NOISE_SCALES if a.name in NOISE_SCALED else ()


def _estimator(
    name: str,
    description: str,
    assumes: str,
    factory: str | Factory,
    model_factory: str | None = None,
    origin: str = registry.BUILT_IN,
) -> Approach:
    """A per-tick estimator (no lock-step code) that reads the sensor, has a model a detector can
    watch and drives the uncertainty-aware controller: every Kalman-type filter, MDTS-L, a plug-in."""
    return Approach(
        name=name,
        description=description,
        assumes=assumes,
        code=None,
        uncertainty_aware=True,
        uses_reading=True,
        uses_twin=True,
        factory=factory,
        origin=origin,
        model_factory=model_factory,
    )


APPROACHES: dict[str, Approach] = {
    a.name: a
    for a in (
        Approach(
            name="GT",
            description="ground truth: the true box temperature, perfect sensing, classical controller",
            assumes="a perfect sensor (unreachable; the reference line)",
            code=lockstep.GT,
            uncertainty_aware=False,
            uses_reading=False,
            uses_twin=False,
        ),
        Approach(
            name="PT",
            description="physical twin: the noisy averaged reading, its σ ignored, classical controller",
            assumes="nothing about noise",
            code=lockstep.PT,
            uncertainty_aware=False,
            uses_reading=True,
            uses_twin=False,
        ),
        Approach(
            name="UAPT",
            description="uncertainty-aware physical twin: the reading ± σ_reading, uncertainty-aware controller",
            assumes="sensor errors independent, σ known",
            code=lockstep.UAPT,
            uncertainty_aware=True,
            uses_reading=True,
            uses_twin=False,
        ),
        Approach(
            name="UADT",
            description="uncertainty-aware digital twin: the model stepped with uncertain parameters, its σ grows",
            assumes="the model is right up to its parameter σ's; never looks at the plant",
            code=lockstep.UADT,
            uncertainty_aware=True,
            uses_reading=False,
            uses_twin=True,
        ),
        Approach(
            name="MDTS",
            description="mitigated DTS: reading and twin fused by inverse variance; twin reset when σ > limit",
            assumes="twin and reading independent and consistent",
            code=lockstep.MDTS,
            uncertainty_aware=True,
            uses_reading=True,
            uses_twin=True,
        ),
        Approach(
            name="DT",
            description="digital twin (paper Fig. 7): the twin stepped with its crisp parameter means, no σ, classical controller",
            assumes="the model and its parameter means are right; never looks at the plant",
            code=None,
            uncertainty_aware=False,
            uses_reading=False,
            uses_twin=True,
            factory="twinbench.estimators.crisp_twin:make_dt",
        ),
        _estimator(
            name="KF",
            description="Kalman filter (filterpy's arithmetic, batched over runs: bit-identical to one filterpy KF per run) on the twin's ZOH model, updated with every reading",
            assumes="linear model; parameter error first-order and white per tick (Q = J Σθ Jᵀ + Q_model); "
            "sensor noise white with known σ (treated as Gaussian)",
            factory="twinbench.baselines.kf:make_stacked_kf",
        ),
        _estimator(
            name="UKF",
            description="unscented Kalman filter (filterpy, one per run) estimating T, Th and G_box",
            assumes="G_box a slow random walk; the other parameters' error first-order and white per tick; "
            "sensor noise white with known σ (treated as Gaussian)",
            factory="twinbench.baselines.ukf:make_ukf",
            model_factory="twinbench.baselines.model_filters:make_ukf",
        ),
        _estimator(
            name="EKF",
            description="extended Kalman filter; on the incubator (linear) it is the KF (BKF), on other plants "
            "filterpy's EKF equations batched",
            assumes="model linearised per tick; parameter error first-order and white per tick (Q = G Σθ Gᵀ + Q_model); "
            "sensor noise white with known σ (treated as Gaussian)",
            factory="twinbench.baselines.batch_kf:make_batch_kf",
            model_factory="twinbench.baselines.model_filters:make_ekf",
        ),
        _estimator(
            name="BKF",
            description="the KF vectorised over runs in numpy (same math as KF)",
            assumes="as KF",
            factory="twinbench.baselines.batch_kf:make_batch_kf",
        ),
        _estimator(
            name="BUKF",
            description="the UKF batched over runs in one compiled pass per tick (same filter as UKF, within 1e-9)",
            assumes="as UKF",
            factory="twinbench.baselines.batch_ukf:make_batch_ukf",
        ),
        _estimator(
            name="EnKF",
            description="ensemble Kalman filter (100 members, perturbed observations) estimating T, Th and G_box, batched",
            assumes="as UKF; the ensemble's mean and covariance stand for the posterior (Monte Carlo error ~ 1/√N)",
            factory="twinbench.baselines.ensemble:make_enkf",
        ),
        _estimator(
            name="PF",
            description="bootstrap particle filter (100 particles, systematic resampling) over T, Th and a jittered G_box, batched",
            assumes="as UKF's model but G_box jittered by 1e-3 W/K per tick (10x the UKF's walk, against sample impoverishment); noise Gaussian; no linearisation, Monte Carlo error ~ 1/√N",
            factory="twinbench.baselines.particle:make_pf",
        ),
        Approach(
            name="UADT-L",
            description="UADT with 'linear' propagation: twin state and parameters one Gaussian, exact ZOH, no dt² term",
            assumes="the model is right up to its parameter σ's (first order in them); never looks at the plant",
            code=None,
            uncertainty_aware=True,
            uses_reading=False,
            uses_twin=True,
            factory="twinbench.estimators.linear_twin:make_uadt_l",
            model_factory="twinbench.estimators.model_linear:make_uadt_l",
        ),
        _estimator(
            name="MDTS-L",
            description="MDTS on the linear twin: fused by inverse variance; T reset with its exact covariance when σ > limit",
            assumes="twin and reading independent; first order in the parameters; the reset corrects T only (not a Kalman update)",
            factory="twinbench.estimators.linear_twin:make_mdts_l",
            model_factory="twinbench.estimators.model_linear:make_mdts_l",
        ),
        _estimator(
            name="VKF",
            description="variance-triggered KF (Trimpe & D'Andrea 2014): BKF updated only when H P⁻ Hᵀ ≥ (0.3 °C)²",
            assumes="as KF; the reading is sent only when requested by the filter's own prediction variance",
            factory="twinbench.baselines.triggered_kf:make_vkf",
            model_factory="twinbench.baselines.model_filters:make_vkf",
        ),
        _estimator(
            name="IKF",
            description="innovation-triggered (send-on-delta) KF: BKF updated only when |y − H x⁻| ≥ 0.5 °C",
            assumes="as KF; no update (and no 'no news' correction) between triggers",
            factory="twinbench.baselines.triggered_kf:make_ikf",
            model_factory="twinbench.baselines.model_filters:make_ikf",
        ),
        _estimator(
            name="PKF",
            description="periodic KF: BKF updated every 10th tick (30 s at the paper's 3 s period)",
            assumes="as KF; open-loop prediction between updates",
            factory="twinbench.baselines.triggered_kf:make_pkf",
            model_factory="twinbench.baselines.model_filters:make_pkf",
        ),
        _estimator(
            name="VKF-F",
            description="VKF whose output fuses every reading (state updated only when H P⁻ Hᵀ ≥ (0.3 °C)²): MDTS's pattern as a KF",
            assumes="as KF; the controller sees the one-step update every tick, the state keeps it only at syncs",
            factory="twinbench.baselines.triggered_kf:make_vkf_fused",
        ),
    )
}

PAPER_APPROACHES: tuple[str, ...] = ("PT", "UAPT", "UADT", "MDTS")
"""The four approaches of the paper's study (Sec. 5.1)."""


def _plugin(obj: object, name: str, origin: str) -> Approach:
    """A plug-in's loaded object as an :class:`Approach` (see the module docstring)."""
    what = registry.plugin_what("approach", name, origin)
    if isinstance(obj, Approach):
        if obj.code is not None or (obj.factory is None and obj.model_factory is None):
            raise TwinbenchError(f"{what}: a plug-in Approach needs code=None and a factory or a model_factory")
        return dataclasses.replace(obj, name=name, origin=origin)
    if not callable(obj):
        raise TwinbenchError(
            f"{what}: expected a factory f(scenario) -> TickEstimator or an Approach, got {type(obj).__name__}"
        )
    return _estimator(
        name=name,
        description=registry.first_doc_line(obj, "(plug-in estimator, no description)"),
        assumes="see the plug-in's documentation",
        factory=obj,  # type: ignore[arg-type]
        origin=origin,
    )


def _builtins() -> dict[str, registry.Entry[Approach]]:
    return {k: registry.Entry(k, a.description, registry.BUILT_IN, (lambda a=a: a)) for k, a in APPROACHES.items()}


REGISTRY: registry.Registry[Approach] = registry.track(registry.Registry("approach", _builtins, _plugin, casefold=True))
"""Built-in approaches and plug-ins (group ``twinbench.estimators``)."""


def approach(name: str, where: str = "") -> Approach:
    """The approach called ``name`` (case-insensitive), a plug-in, or a "module:factory" string;
    a one-line error naming the known ones (prefixed by ``where``)."""
    return REGISTRY.get(name, where)


def check(a: Approach, scenario: Scenario, where: str = "") -> None:
    """Build a plug-in's estimator once for ``scenario`` so a broken plug-in fails before any run."""
    if not a.builtin:
        try:
            a.make_estimator(scenario)
        except TwinbenchError as exc:
            raise TwinbenchError(f"{where}: {exc}" if where else str(exc)) from None


def parse_approaches(text: str) -> tuple[Approach, ...]:
    """``"PT,UAPT"`` -> the records, in order, without duplicates."""
    names = [t for t in (s.strip() for s in text.split(",")) if t]
    if not names:
        raise TwinbenchError("--approaches is empty")
    out: list[Approach] = []
    for n in names:
        a = approach(n, "--approaches")
        if any(o.name == a.name for o in out):
            raise TwinbenchError(f"approach {a.name} listed twice in --approaches")
        out.append(a)
    return tuple(out)
