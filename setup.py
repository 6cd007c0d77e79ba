"""The compiled part of emgpost: the N search's fit loop (emgpost/engine/prefixkernel.c).

Everything else is configured in pyproject.toml. The extension is optional: where it cannot be built (no C
compiler), the package installs without it and ``emgpost.engine.prefix`` runs the same fits in numpy.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "emgpost.engine.prefixkernel",
            ["emgpost/engine/prefixkernel.c"],
            # no fused multiply-adds: the fits keep the numpy path's rounding wherever the order allows
            extra_compile_args=["-O3", "-ffp-contract=off"],
            optional=True,
        )
    ]
)
