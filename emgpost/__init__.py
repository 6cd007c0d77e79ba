"""emgpost: sEMG-enhanced programming by demonstration (Biagiotti et al., T-RO 2023).

The public face for plugins: ``hookimpl``, the value types in ``emgpost.types``,
the protocols in ``emgpost.contracts``, the errors in ``emgpost.errors``,
``emgpost.spline`` for evaluation, ``emgpost.trajectory`` and ``emgpost.atomic``.
"""

from __future__ import annotations

from emgpost.hookspecs import hookimpl

__all__ = ["hookimpl"]
