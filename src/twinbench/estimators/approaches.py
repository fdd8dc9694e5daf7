"""The approaches compared: what each one perceives, with which σ, and which controller it feeds.

The paper's five (Sec. 4.1–4.2): ground truth, physical twin, uncertainty-aware physical twin,
uncertainty-aware digital twin and the mitigated digital twin system, then the Kalman baselines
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

Factory = Callable[["Scenario"], "TickEstimator"]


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

    @property
    def builtin(self) -> bool:
        return self.origin == registry.BUILT_IN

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
            return registry.import_object(self.model_factory, f"approach {self.name}")(model)  # type: ignore[operator, no-any-return]
        what = registry.plugin_what("approach", self.name, self.origin)
        factory = (
            registry.import_object(self.model_factory, what)
            if isinstance(self.model_factory, str)
            else self.model_factory
        )
        est = check_estimator(registry.call_factory(factory, (model,), what), what)
        return PluginEstimator(self.name, est, what)  # type: ignore[return-value]

    def make_estimator(self, scenario: Scenario) -> TickEstimator:
        """The per-tick estimator of this approach for ``scenario`` (a plug-in's checked and wrapped)."""
        from twinbench.estimators.base import PluginEstimator, check_estimator

        if self.factory is None:
            raise TwinbenchError(f"approach {self.name} is not a per-tick estimator")
        if self.builtin:
            assert isinstance(self.factory, str)
            return registry.import_object(self.factory, f"approach {self.name}")(scenario)  # type: ignore[operator, no-any-return]
        what = registry.plugin_what("approach", self.name, self.origin)
        factory = registry.import_object(self.factory, what) if isinstance(self.factory, str) else self.factory
        est = check_estimator(registry.call_factory(factory, (scenario,), what), what)
        return PluginEstimator(self.name, est, what)  # type: ignore[return-value]


APPROACHES: dict[str, Approach] = {
    a.name: a
    for a in (
        Approach(
            "GT",
            "ground truth: the true box temperature, perfect sensing, classical controller",
            "a perfect sensor (unreachable; the reference line)",
            lockstep.GT,
            False,
            False,
            False,
        ),
        Approach(
            "PT",
            "physical twin: the noisy averaged reading, its σ ignored, classical controller",
            "nothing about noise",
            lockstep.PT,
            False,
            True,
            False,
        ),
        Approach(
            "UAPT",
            "uncertainty-aware physical twin: the reading ± σ_reading, uncertainty-aware controller",
            "sensor errors independent, σ known",
            lockstep.UAPT,
            True,
            True,
            False,
        ),
        Approach(
            "UADT",
            "uncertainty-aware digital twin: the model stepped with uncertain parameters, its σ grows",
            "the model is right up to its parameter σ's; never looks at the plant",
            lockstep.UADT,
            True,
            False,
            True,
        ),
        Approach(
            "MDTS",
            "mitigated DTS: reading and twin fused by inverse variance; twin reset when σ > limit",
            "twin and reading independent and consistent",
            lockstep.MDTS,
            True,
            True,
            True,
        ),
        Approach(
            "KF",
            "Kalman filter (filterpy's arithmetic, batched over runs: bit-identical to one filterpy KF per run) on the twin's ZOH model, updated with every reading",
            "linear model; parameter error first-order and white per tick (Q = J Σθ Jᵀ + Q_model); "
            "sensor noise white with known σ (treated as Gaussian)",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.kf:make_stacked_kf",
        ),
        Approach(
            "UKF",
            "unscented Kalman filter (filterpy, one per run) estimating T, Th and G_box",
            "G_box a slow random walk; the other parameters' error first-order and white per tick; "
            "sensor noise white with known σ (treated as Gaussian)",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.ukf:make_ukf",
            model_factory="twinbench.baselines.model_filters:make_ukf",
        ),
        Approach(
            "EKF",
            "extended Kalman filter; on the incubator (linear) it is the KF (BKF), on other plants "
            "filterpy's EKF equations batched",
            "model linearised per tick; parameter error first-order and white per tick (Q = G Σθ Gᵀ + Q_model); "
            "sensor noise white with known σ (treated as Gaussian)",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.batch_kf:make_batch_kf",
            model_factory="twinbench.baselines.model_filters:make_ekf",
        ),
        Approach(
            "BKF",
            "the KF vectorised over runs in numpy (same math as KF)",
            "as KF",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.batch_kf:make_batch_kf",
        ),
        Approach(
            "BUKF",
            "the UKF batched over runs in one compiled pass per tick (same filter as UKF, within 1e-9)",
            "as UKF",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.batch_ukf:make_batch_ukf",
        ),
        Approach(
            "EnKF",
            "ensemble Kalman filter (100 members, perturbed observations) estimating T, Th and G_box, batched",
            "as UKF; the ensemble's mean and covariance stand for the posterior (Monte Carlo error ~ 1/√N)",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.ensemble:make_enkf",
        ),
        Approach(
            "PF",
            "bootstrap particle filter (100 particles, systematic resampling) over T, Th and a jittered G_box, batched",
            "as UKF's model but G_box jittered by 1e-3 W/K per tick (10x the UKF's walk, against sample impoverishment); noise Gaussian; no linearisation, Monte Carlo error ~ 1/√N",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.particle:make_pf",
        ),
        Approach(
            "UADT-L",
            "UADT with 'linear' propagation: twin state and parameters one Gaussian, exact ZOH, no dt² term",
            "the model is right up to its parameter σ's (first order in them); never looks at the plant",
            None,
            True,
            False,
            True,
            factory="twinbench.estimators.linear_twin:make_uadt_l",
            model_factory="twinbench.estimators.model_linear:make_uadt_l",
        ),
        Approach(
            "MDTS-L",
            "MDTS on the linear twin: fused by inverse variance; T reset with its exact covariance when σ > limit",
            "twin and reading independent; first order in the parameters; the reset corrects T only (not a Kalman update)",
            None,
            True,
            True,
            True,
            factory="twinbench.estimators.linear_twin:make_mdts_l",
            model_factory="twinbench.estimators.model_linear:make_mdts_l",
        ),
        Approach(
            "VKF",
            "variance-triggered KF (Trimpe & D'Andrea 2014): BKF updated only when H P⁻ Hᵀ ≥ (0.3 °C)²",
            "as KF; the reading is sent only when requested by the filter's own prediction variance",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.triggered_kf:make_vkf",
            model_factory="twinbench.baselines.model_filters:make_vkf",
        ),
        Approach(
            "IKF",
            "innovation-triggered (send-on-delta) KF: BKF updated only when |y − H x⁻| ≥ 0.5 °C",
            "as KF; no update (and no 'no news' correction) between triggers",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.triggered_kf:make_ikf",
            model_factory="twinbench.baselines.model_filters:make_ikf",
        ),
        Approach(
            "PKF",
            "periodic KF: BKF updated every 10th tick (30 s at the paper's 3 s period)",
            "as KF; open-loop prediction between updates",
            None,
            True,
            True,
            True,
            factory="twinbench.baselines.triggered_kf:make_pkf",
            model_factory="twinbench.baselines.model_filters:make_pkf",
        ),
        Approach(
            "VKF-F",
            "VKF whose output fuses every reading (state updated only when H P⁻ Hᵀ ≥ (0.3 °C)²): MDTS's pattern as a KF",
            "as KF; the controller sees the one-step update every tick, the state keeps it only at syncs",
            None,
            True,
            True,
            True,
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
        if obj.code is not None or obj.factory is None:
            raise TwinbenchError(f"{what}: a plug-in Approach needs code=None and a factory")
        return dataclasses.replace(obj, name=name, origin=origin)
    if not callable(obj):
        raise TwinbenchError(
            f"{what}: expected a factory f(scenario) -> TickEstimator or an Approach, got {type(obj).__name__}"
        )
    return Approach(
        name,
        registry.first_doc_line(obj, "(plug-in estimator, no description)"),
        "see the plug-in's documentation",
        None,
        True,
        True,
        True,
        factory=obj,
        origin=origin,  # type: ignore[arg-type]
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
