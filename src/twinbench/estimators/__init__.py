"""Estimators: the per-tick protocol a plug-in implements (:mod:`twinbench.estimators.base`,
re-exported here), the approach registry (:mod:`~twinbench.estimators.approaches`) and the linear
twin (:mod:`~twinbench.estimators.linear_twin`)."""

from twinbench.estimators.base import (  # the public API of this role, importable as twinbench.estimators
    KnownInputs,
    heater_of,
    TickEstimate,
    TickEstimator,
    Resyncable,
    ESTIMATE_FIELDS,
    PluginEstimator,
    out_state_estimate,
    check_estimator,
    ReadingEstimator,
)

__all__ = [
    "KnownInputs",
    "heater_of",
    "TickEstimate",
    "TickEstimator",
    "Resyncable",
    "ESTIMATE_FIELDS",
    "PluginEstimator",
    "out_state_estimate",
    "check_estimator",
    "ReadingEstimator",
]
