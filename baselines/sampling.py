"""The sampling filters' counts in one record (experiment files' ``[ensemble]``) and the factory
that builds EnKF or PF from it: beside both filters' modules, so neither imports the other's."""

from __future__ import annotations

from dataclasses import dataclass

from twinbench.baselines.ensemble import DEFAULT_MEMBERS, check_count, make_enkf_n
from twinbench.baselines.particle import DEFAULT_PARTICLES, make_pf_n
from twinbench.core.errors import TwinbenchError
from twinbench.system.scenario import Scenario

SAMPLING = ("EnKF", "PF")
"""The approaches whose member / particle count ``[ensemble]`` of an experiment file sets."""


@dataclass(frozen=True)
class EnsembleSettings:
    """Member and particle counts in one record (experiment files' ``[ensemble]``)."""

    members: int = DEFAULT_MEMBERS
    """EnKF members."""
    particles: int = DEFAULT_PARTICLES
    """PF particles (the PF's default, :data:`twinbench.baselines.particle.DEFAULT_PARTICLES`)."""

    def __post_init__(self) -> None:
        check_count("ensemble members", self.members)
        check_count("ensemble particles", self.particles)


def build(name: str, scenario: Scenario, settings: EnsembleSettings) -> object:
    """The sampling filter ``name`` (EnKF or PF) with the counts of ``settings``."""
    if name == "EnKF":
        return make_enkf_n(scenario, settings.members)
    if name == "PF":
        return make_pf_n(scenario, settings.particles)
    raise TwinbenchError(f"{name!r} is not a sampling filter (known: {', '.join(SAMPLING)})")
