"""emgpost: sEMG-enhanced programming by demonstration (Biagiotti et al., T-RO 2023).

The top-level modules are the public face, everything a plugin may import: ``hookimpl``
(here), the value types in ``emgpost.types``, the protocols in ``emgpost.contracts``, the
hooks in ``emgpost.hookspecs``, the errors in ``emgpost.errors``, a job and its typed
results in ``emgpost.job`` and ``emgpost.results``, the trajectory handed to exporters in
``emgpost.trajectory``, ``emgpost.spline``, ``emgpost.orientation``, ``emgpost.problem``,
``emgpost.bounds``, what readers share in ``emgpost.sigma``, ``emgpost.companions`` and
``emgpost.csvtable``, ``emgpost.atomic``, and what exporters share in ``emgpost.export``.
The host's own layers (``semg``, ``engine``, ``jobs``, ``app``) and the pytest plugin
(``testing``) sit above it; docs/architecture.md has the map and the import rules.

For people, the package root is also the door to the Python API of
:mod:`emgpost.api` (the top layer): ``emgpost.fit``, ``emgpost.run`` and
``emgpost.Fit``, loaded by name on first use (PEP 562) so that a plugin's
``from emgpost import hookimpl`` never loads the job machinery. Their types
are declared in ``__init__.pyi``.
"""

from __future__ import annotations

import importlib
from typing import Any

from emgpost.hookspecs import hookimpl

__all__ = ["Fit", "fit", "hookimpl", "run"]
API = frozenset({"Fit", "fit", "run"})


def __getattr__(name: str) -> Any:
    if name in API:
        value = getattr(importlib.import_module("emgpost.api"), name)
        globals()[name] = value  # once: later lookups are plain attribute reads
        return value
    raise AttributeError(f"module 'emgpost' has no attribute {name!r}")
