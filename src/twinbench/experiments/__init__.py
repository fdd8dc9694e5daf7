"""Experiment files (spec), tasks and backends (local, process pool, dask), the runner."""
