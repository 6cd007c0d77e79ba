"""The applications: the ``emgpost`` command line, batch conversion and the watched-folder service.

The top layer: it may import :mod:`emgpost.jobs` and the face; nothing imports it.
"""
