"""The old path of :mod:`emgpost.app.cli`, kept so code written before the layout of issue 16 keeps working.

``import emgpost.cli`` gives the module :mod:`emgpost.app.cli` itself (not a copy), so
attributes, monkeypatches and ``isinstance`` checks all agree. New code imports :mod:`emgpost.app.cli`.
"""

import importlib
import sys

sys.modules[__name__] = importlib.import_module("emgpost.app.cli")

if __name__ == "__main__":  # ``python -m emgpost.cli``
    sys.modules[__name__].console()
