"""The JSON Schemas of the files emgpost reads and writes, shipped as the package ``emgpost.schemas``.

This folder sits at the top of the repository, beside ``emgpost/`` and ``plugins/``, and pyproject's
``package-dir`` maps it into the package, so the one copy here is what an editable install and a wheel
both read: ``importlib.resources.files("emgpost.schemas") / "manifest.schema.json"``.

- ``job.schema.json``: a job file (TOML or JSON); generated from the ``JobOptions`` fields
  (``emgpost config --schema > schemas/job.schema.json``; a test checks the copy is current).
- ``manifest.schema.json``: every job's ``manifest.json``.
- ``trajectory.schema.json``: the ``spline-json`` exporter's ``trajectory.json``.
"""
