"""Shared code of the program exporters, public for third-party exporters.

- :mod:`emgpost.export.margins`: every demonstrated sample's own exact
  constraint, evaluated at any point (``SampleConstraints``);
- :mod:`emgpost.export.paths`: controller path models (blended lines,
  interpolating cubic, servo polyline) and the check of every sample against
  them (``ProgramPath``, ``check``, ``Certificate``);
- :mod:`emgpost.export.viapoints`: the via-point reduction;
- :mod:`emgpost.export.program`: the one call an exporter makes, from a
  ``Trajectory`` to points, blends and orientations, and the certificate of
  the written file.
"""
