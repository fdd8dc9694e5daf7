"""Comparators from classical state estimation (filterpy-based), importable as ``twinbench.baselines``."""
