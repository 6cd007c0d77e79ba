"""The old path of :mod:`emgpost.run.pipeline`, kept so code written before the layout of issue 16 keeps working.

``import emgpost.pipeline`` gives the module :mod:`emgpost.run.pipeline` itself (not a copy), so
attributes, monkeypatches and ``isinstance`` checks all agree. New code imports :mod:`emgpost.run.pipeline`.
"""

import importlib
import sys

sys.modules[__name__] = importlib.import_module("emgpost.run.pipeline")
