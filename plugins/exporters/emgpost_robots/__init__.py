"""Robot-program exporters: KUKA KRL, ABB RAPID, Universal Robots URScript.

Each program is reduced to few via points (:mod:`emgpost_robots.viapoints`)
whose controller path, including the corner blends the tolerance allows,
stays within each sample's tolerance of the fitted spline; the header of
every program names the demonstration, the emgpost version and the units.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from emgpost import hookimpl, lazy

if TYPE_CHECKING:
    from collections.abc import Callable

    from emgpost.contracts import Exporter
    from emgpost_robots.krl import Krl
    from emgpost_robots.rapid import Rapid
    from emgpost_robots.urscript import UrScript, UrServoj

__all__ = ["Krl", "Rapid", "UrScript", "UrServoj", "register_exporters"]

# the exporters imported on first use: `emgpost --help` imports this module (for its commands, if any) and not them;
# no __dir__, as pluggy reads every attribute dir() lists when the plugin is registered
__getattr__ = lazy.exports(globals(), ("emgpost_robots.krl", "emgpost_robots.rapid", "emgpost_robots.urscript"))[0]


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register krl, rapid, urscript and urscript-servoj."""
    from emgpost_robots.krl import Krl
    from emgpost_robots.rapid import Rapid
    from emgpost_robots.urscript import UrScript, UrServoj

    register(Krl())
    register(Rapid())
    register(UrScript())
    register(UrServoj())
