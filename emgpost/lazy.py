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
import sys
import types
from collections.abc import Callable
from typing import Any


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
