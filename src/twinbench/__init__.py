"""twinbench: digital twins under uncertainty — the paper's uncertainty mitigation (MDTS) and its baselines."""

from __future__ import annotations

from importlib import metadata

from twinbench.core.paths import configure_numba_cache

configure_numba_cache()  # before any kernel module imports numba: never cache into the package

try:
    __version__ = metadata.version("twinbench")
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
