"""emgpost-fanuc: a Fanuc TP exporter and a three-level mapper, registered through emgpost's entry points."""

from __future__ import annotations

from typing import Any

from emgpost import hookimpl
from emgpost_fanuc.ls import FanucLsExporter
from emgpost_fanuc.mapper import ThreeLevelMapper

__all__ = ["FanucLsExporter", "ThreeLevelMapper"]


@hookimpl
def register_exporters(register: Any) -> None:
    """The Fanuc TP exporter."""
    register(FanucLsExporter())


@hookimpl
def register_stiffness_mappers(register: Any) -> None:
    """The three-level mapper."""
    register(ThreeLevelMapper())
