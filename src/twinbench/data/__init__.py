"""Recorded runs of the real incubator: loader and pinned fetch."""
