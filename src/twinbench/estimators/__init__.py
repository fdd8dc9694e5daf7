"""Estimators: the per-tick protocol a plug-in implements (:mod:`twinbench.estimators.base`,
re-exported here), the approach registry (:mod:`~twinbench.estimators.approaches`) and the linear
twin (:mod:`~twinbench.estimators.linear_twin`)."""

from twinbench.estimators.base import (  # the public API of this role, importable as twinbench.estimators
    ESTIMATE_FIELDS,
    KnownInputs,
    PluginEstimator,
    ReadingEstimator,
    Resyncable,
    TickEstimate,
    TickEstimator,
    check_estimator,
    heater_of,
    out_state_estimate,
)

__all__ = [
    "ESTIMATE_FIELDS",
    "KnownInputs",
    "PluginEstimator",
    "ReadingEstimator",
    "Resyncable",
    "TickEstimate",
    "TickEstimator",
    "check_estimator",
    "heater_of",
    "out_state_estimate",
]
