"""Plant-specialised kernels: a generated module written to the user cache and imported once.

A kernel that calls a plant's own right-hand sides directly (so numba can inline and vectorise
them, and cache the result) cannot be a closure over them: numba does not cache closures. So the
engines write a small module naming the plant's functions (``from <module> import <name>``) to
``<user cache>/kernels/<kind>_<key>.py`` (:func:`twinbench.core.paths.user_cache_dir`) and import
it; numba caches its kernels like twinbench's own. The key is a SHA-256 of all twinbench sources
(:func:`twinbench.core.paths.source_key`), the generated text and the plant modules' source files,
so a change of any of them gives a new module. Used by :func:`twinbench.engines.model_loop.
specialised_kernel` (``paper_``) and :func:`twinbench.engines.tick_loop.kernel` (``tick_``);
the writer itself is :mod:`twinbench.core.generated` (the plant right-hand sides of
:mod:`twinbench.system.expr` use it too).
"""

from __future__ import annotations

import sys

from twinbench.core.generated import generated_key, load_generated

__all__ = ["generated_key", "importable", "load_generated"]


def importable(fn: object) -> tuple[str, str] | None:
    """(module, name) under which the cfunc ``fn`` is a module global, or None."""
    py = getattr(fn, "_pyfunc", None)
    mod, name = getattr(py, "__module__", None), getattr(py, "__qualname__", "")
    if py is None or not mod or mod == "__main__" or "." in name or "<" in name:
        return None
    return (mod, name) if getattr(sys.modules.get(mod), name, None) is fn else None
