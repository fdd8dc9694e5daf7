"""The approaches compared: what each one perceives, with which σ, and which controller it feeds.

The paper's five (Sec. 4.1–4.2): ground truth, physical twin, uncertainty-aware physical twin,
uncertainty-aware digital twin and the mitigated digital twin system. Each is a record; the engines
(:mod:`twinbench.lockstep` for the paper semantics) read its ``code``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from twinbench import lockstep
from twinbench.errors import TwinbenchError

if TYPE_CHECKING:
    from twinbench.estimators import TickEstimator
    from twinbench.harness import Scenario


@dataclass(frozen=True)
class Approach:
    """One approach: how the perceived temperature T ± σ is formed and how it is used."""

    name: str
    description: str
    assumes: str
    code: int | None
    """Lock-step kernel code (paper semantics); None for a per-tick estimator."""
    uncertainty_aware: bool
    """True: the uncertainty-aware controller (P(T ≤ lower) ≥ c ...); False: the classical one."""
    uses_reading: bool
    uses_twin: bool
    factory: str | None = None
    """``"module:function"`` building the per-tick estimator from a scenario (imported lazily)."""

    def make_estimator(self, scenario: Scenario) -> TickEstimator:
        """The per-tick estimator of this approach for ``scenario``."""
        if self.factory is None:
            raise TwinbenchError(f"approach {self.name} is not a per-tick estimator")
        module, _, func = self.factory.partition(":")
        return getattr(importlib.import_module(module), func)(scenario)


APPROACHES: dict[str, Approach] = {
    a.name: a
    for a in (
        Approach(
            "GT", "ground truth: the true box temperature, perfect sensing, classical controller",
            "a perfect sensor (unreachable; the reference line)", lockstep.GT, False, False, False,
        ),
        Approach(
            "PT", "physical twin: the noisy averaged reading, its σ ignored, classical controller",
            "nothing about noise", lockstep.PT, False, True, False,
        ),
        Approach(
            "UAPT", "uncertainty-aware physical twin: the reading ± σ_reading, uncertainty-aware controller",
            "sensor errors independent, σ known", lockstep.UAPT, True, True, False,
        ),
        Approach(
            "UADT", "uncertainty-aware digital twin: the model stepped with uncertain parameters, its σ grows",
            "the model is right up to its parameter σ's; never looks at the plant", lockstep.UADT, True, False, True,
        ),
        Approach(
            "MDTS", "mitigated DTS: reading and twin fused by inverse variance; twin reset when σ > limit",
            "twin and reading independent and consistent", lockstep.MDTS, True, True, True,
        ),
        Approach(
            "KF", "Kalman filter (filterpy, one per run) on the twin's ZOH model, updated with every reading",
            "linear model; parameter error first-order and white per tick (Q = J Σθ Jᵀ + Q_model); "
            "sensor noise white with known σ (treated as Gaussian)",
            None, True, True, True, factory="twinbench.baselines.kf:make_kf",
        ),
        Approach(
            "UKF", "unscented Kalman filter (filterpy, one per run) estimating T, Th and G_box",
            "G_box a slow random walk; the other parameters' error first-order and white per tick; "
            "sensor noise white with known σ (treated as Gaussian)",
            None, True, True, True, factory="twinbench.baselines.ukf:make_ukf",
        ),
        Approach(
            "BKF", "the KF vectorised over runs in numpy (same math as KF)",
            "as KF", None, True, True, True, factory="twinbench.baselines.batch_kf:make_batch_kf",
        ),
        Approach(
            "UADT-L", "UADT with 'linear' propagation: twin state and parameters one Gaussian, exact ZOH, no dt² term",
            "the model is right up to its parameter σ's (first order in them); never looks at the plant",
            None, True, False, True, factory="twinbench.linear_twin:make_uadt_l",
        ),
        Approach(
            "MDTS-L", "MDTS on the linear twin: fused by inverse variance; T reset with its exact covariance when σ > limit",
            "twin and reading independent; first order in the parameters; the reset corrects T only (not a Kalman update)",
            None, True, True, True, factory="twinbench.linear_twin:make_mdts_l",
        ),
        Approach(
            "VKF", "variance-triggered KF (Trimpe & D'Andrea 2014): BKF updated only when H P⁻ Hᵀ ≥ (0.3 °C)²",
            "as KF; the reading is sent only when requested by the filter's own prediction variance",
            None, True, True, True, factory="twinbench.baselines.triggered_kf:make_vkf",
        ),
        Approach(
            "IKF", "innovation-triggered (send-on-delta) KF: BKF updated only when |y − H x⁻| ≥ 0.5 °C",
            "as KF; no update (and no 'no news' correction) between triggers",
            None, True, True, True, factory="twinbench.baselines.triggered_kf:make_ikf",
        ),
        Approach(
            "PKF", "periodic KF: BKF updated every 10th tick (30 s at the paper's 3 s period)",
            "as KF; open-loop prediction between updates",
            None, True, True, True, factory="twinbench.baselines.triggered_kf:make_pkf",
        ),
        Approach(
            "VKF-F", "VKF whose output fuses every reading (state updated only when H P⁻ Hᵀ ≥ (0.3 °C)²): MDTS's pattern as a KF",
            "as KF; the controller sees the one-step update every tick, the state keeps it only at syncs",
            None, True, True, True, factory="twinbench.baselines.triggered_kf:make_vkf_fused",
        ),
    )
}

PAPER_APPROACHES: tuple[str, ...] = ("PT", "UAPT", "UADT", "MDTS")
"""The four approaches of the paper's study (Sec. 5.1)."""


def approach(name: str) -> Approach:
    """The approach called ``name`` (case-insensitive); a one-line error naming the known ones."""
    key = name.strip().upper()
    if key not in APPROACHES:
        known = ", ".join(APPROACHES)
        raise TwinbenchError(f"unknown approach {name!r} (known: {known})")
    return APPROACHES[key]


def parse_approaches(text: str) -> tuple[Approach, ...]:
    """``"PT,UAPT"`` -> the records, in order, without duplicates."""
    names = [t for t in (s.strip() for s in text.split(",")) if t]
    if not names:
        raise TwinbenchError("--approaches is empty")
    out: list[Approach] = []
    for n in names:
        a = approach(n)
        if a in out:
            raise TwinbenchError(f"approach {a.name} listed twice in --approaches")
        out.append(a)
    return tuple(out)
