"""Registries of approaches, detectors and plant presets: the built-ins plus plug-ins.

A registry maps a name to an :class:`Entry` (name, one-line description, origin, loader). Three
sources fill it:

* the built-ins of the owning module (origin ``"built-in"``);
* entry points of the registry's group (:data:`GROUPS`: ``twinbench.estimators``,
  ``twinbench.detectors``, ``twinbench.plants``) of installed distributions, origin
  ``"entry point NAME = module:attr (dist VERSION)"``;
* a ``"package.module:factory"`` string given wherever a name is accepted, origin the string
  itself (the string is also the entry's name, so results are labelled with it).

Loading is lazy and explicit. The entry points of a group are scanned (metadata only, nothing
imported) the first time the registry is asked for a plug-in or for its list; the scan is memoised
on the :class:`Registry` object — the only memo here — and :meth:`Registry.refresh` (or
:func:`refresh_all`) forgets it, e.g. after installing a package in the same process. A built-in
name is answered without scanning. A plug-in's module is imported only when that entry is loaded.

Every failure is a :class:`~twinbench.core.errors.TwinbenchError` naming the plug-in: a module that
does not import, a factory that raises, an object without the protocol's methods, a name that
clashes with a built-in (or with another plug-in).
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from twinbench.core.errors import TwinbenchError

T = TypeVar("T")

BUILT_IN = "built-in"
GROUPS = {
    "approach": "twinbench.estimators",
    "detector": "twinbench.detectors",
    "plant preset": "twinbench.plants",
    "study": "twinbench.studies",
}
"""Entry-point group of each registry kind (names fixed by issue 13: a contract with plug-in
packages, not module paths; ``twinbench.studies``: the ``reproduce`` subcommands)."""


@dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered name."""

    name: str
    """The name used in experiment files and on the command line (a "module:factory" string for
    an ad-hoc plug-in)."""
    description: str
    """One line, shown by ``twinbench list`` (a plug-in's: the first docstring line of its object)."""
    origin: str
    """``"built-in"``, ``"entry point NAME = VALUE (DIST VERSION)"`` or the "module:factory" string."""
    load: Callable[[], T]
    """Returns the registered value (validated); may import the plug-in's module."""
    spec: str = ""
    """A plug-in's "module:attr" (empty for a built-in)."""

    @property
    def builtin(self) -> bool:
        return self.origin == BUILT_IN


def plugin_what(kind: str, name: str, origin: str) -> str:
    """How messages name a plug-in: ``approach plug-in 'X' (entry point ...)`` or ``approach 'm:f'``."""
    return f"{kind} {name!r}" if name == origin else f"{kind} plug-in {name!r} ({origin})"


def is_spec(name: str) -> bool:
    """True for a ``"package.module:factory"`` string (rather than a registered name)."""
    module, sep, attr = name.partition(":")
    return bool(sep) and bool(module.strip()) and bool(attr.strip())


PLUGIN_FAULTS: tuple[type[BaseException], ...] = (Exception, SystemExit, KeyboardInterrupt)
"""What a plug-in's code may raise that twinbench turns into a one-line error naming the plug-in:
any exception, and also ``sys.exit()`` and ``KeyboardInterrupt`` raised *by the plug-in* (which
would otherwise end twinbench silently with exit 0 or a traceback)."""


def import_object(spec: str, what: str) -> object:
    """The object named by ``"package.module:attr[.attr...]"``; one-line error naming ``what``."""
    if not is_spec(spec):
        raise TwinbenchError(f"{what}: {spec!r} is not of the form 'package.module:factory'")
    module_name, _, attr = spec.partition(":")
    try:
        obj: object = importlib.import_module(module_name.strip())
    except PLUGIN_FAULTS as exc:
        raise TwinbenchError(
            f"{what}: cannot import module {module_name.strip()!r}: {type(exc).__name__}: {exc}"
        ) from None
    for part in attr.strip().split("."):
        if not hasattr(obj, part):
            raise TwinbenchError(f"{what}: module {module_name.strip()!r} has no attribute {attr.strip()!r}")
        obj = getattr(obj, part)
    return obj


def first_doc_line(obj: object, fallback: str) -> str:
    """The first line of ``obj``'s docstring, or ``fallback``."""
    doc = (getattr(obj, "__doc__", None) or "").strip()
    return doc.splitlines()[0].strip() if doc else fallback


def call_factory(
    factory: object, args: tuple[object, ...], what: str, params: tuple[tuple[str, object], ...] = ()
) -> object:
    """``factory(*args, **dict(params))``; a factory that is not callable or raises
    (:data:`PLUGIN_FAULTS`) gives a one-line error."""
    if not callable(factory):
        raise TwinbenchError(f"{what}: {factory!r} is not callable")
    try:
        return factory(*args, **dict(params))
    except TwinbenchError as exc:
        raise TwinbenchError(f"{what}: {exc}") from None
    except PLUGIN_FAULTS as exc:
        raise TwinbenchError(f"{what}: factory raised {type(exc).__name__}: {exc}") from None


@dataclass
class Registry(Generic[T]):
    """Built-ins plus the entry points of one group plus "module:factory" strings.

    ``adapt(obj, name, origin)`` turns a plug-in's loaded object into the registry's value type
    and checks it against the protocol (raising :class:`TwinbenchError` naming it, see
    :func:`plugin_what`).
    """

    kind: str
    """"approach", "detector" or "plant preset" (in messages, and the key of :data:`GROUPS`)."""
    builtins: Callable[[], Mapping[str, Entry[T]]]
    adapt: Callable[[object, str, str], T]
    casefold: bool = False
    """True: names match case-insensitively (built-in names are upper case, as approaches)."""
    _scanned: dict[str, Entry[T]] | None = field(default=None, repr=False, compare=False)
    """The memo of the entry-point scan (None: not scanned yet)."""

    @property
    def group(self) -> str:
        return GROUPS[self.kind]

    def refresh(self) -> None:
        """Forget the entry-point scan; the next plug-in lookup scans again."""
        self._scanned = None

    def _key(self, name: str) -> str:
        return name.strip().upper() if self.casefold else name.strip()

    def _plugin_entry(self, ep: importlib.metadata.EntryPoint) -> Entry[T]:
        dist = getattr(ep, "dist", None)
        where = f" ({dist.metadata['Name']} {dist.version})" if dist is not None else ""
        origin = f"entry point {ep.name} = {ep.value}{where}"
        what = plugin_what(self.kind, ep.name, origin)

        def load() -> T:
            obj = import_object(ep.value, what)
            return self.adapt(obj, ep.name, origin)

        return Entry(ep.name, "", origin, load, ep.value)

    def plugins(self) -> dict[str, Entry[T]]:
        """The entry points of :attr:`group` (scanned once, see the module docstring)."""
        if self._scanned is None:
            builtin = {self._key(k) for k in self.builtins()}
            found: dict[str, Entry[T]] = {}
            for ep in importlib.metadata.entry_points(group=self.group):
                entry = self._plugin_entry(ep)
                key = self._key(ep.name)
                if key in builtin:
                    raise TwinbenchError(
                        f"{self.kind} plug-in {ep.name!r} ({entry.origin}): "
                        f"the name clashes with a built-in {self.kind}"
                    )
                if key in found and found[key].origin != entry.origin:
                    raise TwinbenchError(
                        f"{self.kind} plug-in {ep.name!r}: registered twice ({found[key].origin}; {entry.origin})"
                    )
                if is_spec(ep.name):
                    raise TwinbenchError(
                        f"{self.kind} plug-in {ep.name!r} ({entry.origin}): a name may not contain ':'"
                    )
                found[key] = entry
            self._scanned = found
        return self._scanned

    def names(self) -> list[str]:
        """Built-in names, then plug-in names (scans the entry points)."""
        return [*self.builtins(), *(e.name for e in self.plugins().values())]

    def entries(self) -> list[Entry[T]]:
        """Every built-in and plug-in entry, plug-ins loaded (for their descriptions)."""
        out = list(self.builtins().values())
        for e in self.plugins().values():
            e.load()  # checks the protocol
            raw = import_object(e.spec, plugin_what(self.kind, e.name, e.origin))
            out.append(Entry(e.name, describe(raw, "(no description)"), e.origin, e.load, e.spec))
        return out

    def entry(self, name: str, where: str = "") -> Entry[T]:
        """The entry called ``name`` (or the ad-hoc entry of a "module:factory" string)."""
        prefix = f"{where}: " if where else ""
        if not isinstance(name, str) or not name.strip():
            raise TwinbenchError(f"{prefix}expected a {self.kind} name, got {name!r}")
        if is_spec(name):
            spec = name.strip()
            what = plugin_what(self.kind, spec, spec)
            return Entry(spec, "", spec, lambda: self.adapt(import_object(spec, what), spec, spec), spec)
        key = self._key(name)
        builtins = {self._key(k): e for k, e in self.builtins().items()}
        if key in builtins:
            return builtins[key]
        plugins = self.plugins()
        if key in plugins:
            return plugins[key]
        known = ", ".join(self.names())
        raise TwinbenchError(f"{prefix}unknown {self.kind} {name!r} (known: {known}; or 'package.module:factory')")

    def get(self, name: str, where: str = "") -> T:
        """The value registered as ``name`` (loaded and checked)."""
        return self.entry(name, where).load()


def describe(value: object, fallback: str) -> str:
    """A plug-in object's one line: its ``description`` attribute, else its docstring's first line."""
    text = getattr(value, "description", None)
    if isinstance(text, str) and text.strip():
        return " ".join(text.split())
    return first_doc_line(value, fallback)


_ALL: list[Registry[object]] = []


def track(reg: Registry[T]) -> Registry[T]:
    """Note ``reg`` for :func:`refresh_all` and return it."""
    _ALL.append(reg)  # type: ignore[arg-type]
    return reg


def refresh_all() -> None:
    """Forget every registry's entry-point scan (after installing a plug-in in this process)."""
    for reg in _ALL:
        reg.refresh()
