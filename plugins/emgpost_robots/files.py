"""Moved to :mod:`emgpost.export.files` (public, for third-party exporters); re-exported here."""

from __future__ import annotations

from emgpost.export.files import check_free, check_out_dir, identifier, write_all

__all__ = ["check_free", "check_out_dir", "identifier", "write_all"]
