"""The old path of :mod:`emgpost.testing.synth`, kept so code written before the layout of issue 16 keeps working.

``import emgpost.synth`` gives the module :mod:`emgpost.testing.synth` itself (not a copy), so
attributes, monkeypatches and ``isinstance`` checks all agree. New code imports :mod:`emgpost.testing.synth`.
"""

import importlib
import sys

sys.modules[__name__] = importlib.import_module("emgpost.testing.synth")
