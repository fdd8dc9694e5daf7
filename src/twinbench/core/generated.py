"""Generated modules: Python text written to the user cache and imported once, so numba caches it.

numba caches neither closures nor functions without a source file, so code generated for a
plant (:mod:`twinbench.system.expr`'s right-hand sides, :mod:`twinbench.engines.codegen`'s
plant-specialised kernels) is written as a module to ``<user cache>/kernels/<kind>_<key>.py``
(:func:`twinbench.core.paths.user_cache_dir`) and imported; numba caches its functions like
twinbench's own, and ``inspect.getsource`` reads them. The key is a SHA-256 of all twinbench
sources (:func:`twinbench.core.paths.source_key`), the generated text and the source files of the
modules it names, so a change of any of them gives a new module.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from types import ModuleType

from twinbench.core import paths


def generated_key(text: str, modules: tuple[str, ...]) -> str:
    """The 24-hex-digit key of a generated module: twinbench's sources, ``text`` (with its
    ``{key}`` placeholder unfilled) and each plant module's source file (its name if it has none)."""
    h = hashlib.sha256(paths.source_key().encode())
    h.update(text.encode())
    for mod in dict.fromkeys(modules):
        origin = getattr(importlib.util.find_spec(mod), "origin", None)
        if origin and origin.endswith(".py"):
            with open(origin, "rb") as src:
                h.update(src.read())
        else:
            h.update(mod.encode())
    return h.hexdigest()[:24]


def load_generated(kind: str, text: str, modules: tuple[str, ...]) -> ModuleType | None:
    """Write ``text`` (``{key}`` replaced by its key) as ``<user cache>/kernels/<kind>_<key>.py``
    unless it is there (atomically: a temporary file renamed), import it as
    ``twinbench._kernels.<kind>_<key>`` and return the module; None if it cannot be written or
    imported (the caller then runs its generic kernel)."""
    key = generated_key(text, modules)
    name = f"twinbench._kernels.{kind}_{key}"
    try:
        folder = paths.user_cache_dir() / "kernels"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{kind}_{key}.py"
        if not path.is_file():
            tmp = folder / f".{kind}_{key}.{os.getpid()}.tmp"
            tmp.write_text(text.replace("{key}", key), encoding="utf-8")
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            return None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except (OSError, ImportError, SyntaxError):
        sys.modules.pop(name, None)
        return None
    return module
