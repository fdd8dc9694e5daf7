"""Metrics: switch errors, coverage, NEES/NIS, alarms and latency, paired comparisons, solver error."""
