"""The old path of :mod:`emgpost.app.service`, kept so code written before the layout of issue 16 keeps working.

``import emgpost.service`` gives the module :mod:`emgpost.app.service` itself (not a copy), so
attributes, monkeypatches and ``isinstance`` checks all agree. New code imports :mod:`emgpost.app.service`.
"""

import importlib
import sys

sys.modules[__name__] = importlib.import_module("emgpost.app.service")
