"""Running a job: the plugin manager and registry, the host's defaults, the pipeline, job files and the manifest.

Imports :mod:`emgpost.engine`, :mod:`emgpost.semg` and the face; never a plugin (plugins are found through entry points).
"""
