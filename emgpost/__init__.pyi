# The types of the package root: hookimpl, and the Python API that __init__.py loads on first use (PEP 562).
from emgpost.api import Fit as Fit
from emgpost.api import fit as fit
from emgpost.api import run as run
from emgpost.hookspecs import hookimpl as hookimpl

__all__ = ["Fit", "fit", "hookimpl", "run"]
