"""emgpost: sEMG-enhanced programming by demonstration (Biagiotti et al., T-RO 2023).

The top-level modules are the public face, everything a plugin may import: ``hookimpl``
(here), the value types in ``emgpost.types``, the protocols in ``emgpost.contracts``, the
hooks in ``emgpost.hookspecs``, the errors in ``emgpost.errors``, a job and its typed
results in ``emgpost.job`` and ``emgpost.results``, the trajectory handed to exporters in
``emgpost.trajectory``, ``emgpost.spline``, ``emgpost.orientation``, ``emgpost.problem``,
``emgpost.bounds``, what readers share in ``emgpost.sigma``, ``emgpost.companions`` and
``emgpost.csvtable``, ``emgpost.atomic``, and what exporters share in ``emgpost.export``.
The host's own layers (``semg``, ``fit``, ``run``, ``app``) and the pytest plugin
(``testing``) sit above it; docs/architecture.md has the map and the import rules.
"""

from __future__ import annotations

from emgpost.hookspecs import hookimpl

__all__ = ["hookimpl"]
