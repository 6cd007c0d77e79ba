"""Modules imported on first use, so a stage pays for its heavy imports only when it runs (start-up stays at the import floor).

``signal = lazy.module("scipy.signal")`` binds a stand-in; the first attribute
read (``signal.butter``) imports the real module, which from then on answers
every read. ``emgpost --help`` and a job file check never import scipy.signal
this way, and a CSV demonstration with a σ column never runs the sEMG chain
that needs it.

``__getattr__, __dir__ = lazy.exports(globals(), (module, ...))`` does the same for
a package's names (PEP 562): ``emgpost.export`` and ``emgpost.testing`` list
them in ``__all__`` and import each from its module on first use.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import re
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast


class _Lazy(types.ModuleType):
    def __getattr__(self, attr: str) -> Any:
        real = importlib.import_module(self.__dict__["_emgpost_target"])
        self.__dict__.update(real.__dict__)  # later reads skip __getattr__
        return getattr(real, attr)

    def __dir__(self) -> list[str]:
        return dir(importlib.import_module(self.__dict__["_emgpost_target"]))


def module(name: str) -> Any:
    """The module ``name`` if it is imported already, else a stand-in that imports it on first use."""
    if name in sys.modules:
        return sys.modules[name]
    stub = _Lazy(name)
    stub.__dict__["_emgpost_target"] = name
    return stub


def exports(
    namespace: dict[str, Any],
    modules: tuple[str, ...],
    *,
    missing: Callable[[str, ModuleNotFoundError], Exception | None] | None = None,
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A package's ``__getattr__`` and ``__dir__`` for the names in its ``__all__`` that it does not define itself.

    Such a name is imported on first access from the first of ``modules`` that has it, then kept in the package
    (``namespace``, its ``globals()``), so importing the package costs none of them. ``missing(name, error)``
    gives the error to raise instead of a failed import (a missing optional dependency), or None to let it be.
    """
    package = namespace["__name__"]
    names = frozenset(namespace["__all__"])

    def __getattr__(name: str) -> Any:
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        for module in modules:
            try:
                found = importlib.import_module(module)
            except ModuleNotFoundError as exc:
                instead = None if missing is None else missing(name, exc)
                if instead is None:
                    raise
                raise instead from exc
            if hasattr(found, name):
                value = getattr(found, name)
                namespace[name] = value
                return value
        raise AttributeError(f"module {package!r} lists {name!r} but none of {', '.join(modules)} defines it")

    def __dir__() -> list[str]:
        return sorted({*namespace, *names})

    return __getattr__, __dir__


class _Pattern:
    __slots__ = ("_args", "_compiled")

    def __init__(self, source: str, flags: int) -> None:
        self._args = (source, flags)
        self._compiled: re.Pattern[str] | None = None

    def __getattr__(self, attr: str) -> Any:
        if self._compiled is None:
            self._compiled = re.compile(*self._args)
        return getattr(self._compiled, attr)


def pattern(source: str, flags: int = 0) -> re.Pattern[str]:
    """``re.compile(source, flags)`` when first used (``.finditer``, ``.match``, ...), not when its module is imported.

    A program exporter's read-back patterns are compiled by the first export, not by ``emgpost plugins``, which
    imports every exporter. Only for patterns used through their methods: ``re.findall(p, ...)`` and
    ``isinstance(p, re.Pattern)`` want the compiled object.
    """
    return cast("re.Pattern[str]", _Pattern(source, flags))


def extension(name: str) -> types.ModuleType | None:
    """The compiled module ``name`` (``scipy.signal._sosfilt``) loaded from its file alone, or None.

    Importing ``scipy.signal._sosfilt`` the usual way runs ``scipy/signal/__init__.py`` first, which imports
    most of scipy (0.5 s and more); the kernel itself needs none of it. Loaded from its file, it is the same
    code and gives the same bits. None where the file is not where this scipy keeps it (the caller then
    imports the public function instead); an already imported one is returned as it is.
    """
    if name in sys.modules:
        return sys.modules[name]
    package, _, leaf = name.rpartition(".")
    top = importlib.import_module(name.partition(".")[0])  # scipy itself is light (the import floor)
    folder = Path(top.__file__ or "").parent.joinpath(*package.split(".")[1:])
    try:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"{leaf}{suffix}"
            spec = importlib.util.spec_from_file_location(name, path) if path.is_file() else None
            if spec is not None and spec.loader is not None:
                module = importlib.util.module_from_spec(spec)
                sys.modules[name] = module  # as an import does: loaded once, found by a later import of its package
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    sys.modules.pop(name, None)
                    raise
                return module
    except Exception:  # another layout or build: the caller's public fallback gives the same results
        return None
    return None


class _Deferred:
    """A meta path finder: the modules ``names`` found as usual, but handed out unexecuted (importlib's LazyLoader)."""

    def __init__(self, names: frozenset[str]) -> None:
        self.names = names

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in self.names:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        spec.loader = importlib.util.LazyLoader(spec.loader)
        return spec


def defer(names: tuple[str, ...]) -> None:
    """Import the modules ``names`` on their first attribute read from now on, wherever the import comes from.

    For modules that a library imports but this process never uses: scipy's array-API layer clones the whole
    numpy namespace (``from numpy import *``) the first time any scipy subpackage is imported, which imports
    ``numpy.f2py`` and ``numpy.testing`` (about 45 ms of every job, measured by bench/startup_bench.py) though
    nothing reads them. Deferred, each is a module object whose code runs when it is first used, so a later user
    sees the real module. Modules already imported are left as they are. The command line calls this for its
    own process only; importing emgpost as a library changes nothing.
    """
    wanted = frozenset(n for n in names if n not in sys.modules)
    if wanted and not any(isinstance(f, _Deferred) and f.names >= wanted for f in sys.meta_path):
        sys.meta_path.insert(0, _Deferred(wanted))
