"""emgpost-fanuc: a Fanuc TP exporter and a three-level mapper, registered through emgpost's entry points."""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

from emgpost import hookimpl, lazy

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import Exporter, StiffnessMapper
    from emgpost_fanuc.ls import FanucLsExporter
    from emgpost_fanuc.mapper import ThreeLevelMapper

__all__ = ["FanucLsExporter", "ThreeLevelMapper"]

# the classes imported on first use: `emgpost --help` imports this module (for its commands, if any) and not them;
# no __dir__, as pluggy reads every attribute dir() lists when the plugin is registered
__getattr__ = lazy.exports(globals(), ("emgpost_fanuc.ls", "emgpost_fanuc.mapper"))[0]


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """The Fanuc TP exporter."""
    from emgpost_fanuc.ls import FanucLsExporter

    register(FanucLsExporter())


@hookimpl
def register_stiffness_mappers(register: Callable[[StiffnessMapper], None]) -> None:
    """The three-level mapper."""
    # its map takes no sample times t: the host calls such a mapper with the four positional arguments
    # (emgpost.contracts.StiffnessMapper), which the protocol's one signature cannot say
    from emgpost_fanuc.mapper import ThreeLevelMapper

    register(cast("StiffnessMapper", ThreeLevelMapper()))
