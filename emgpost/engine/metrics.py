"""The paper's trajectory metrics, before (the demonstration) and after (the fit).

Table II: peak and mean ||velocity|| and ||acceleration||; Table III: J1, J2;
sec. VI-D: jerk MAV (mean of |jerk|) and MHAV (mean of the |jerk| values above
Q3 + 1.5 IQR of their own distribution, the upper outliers); plus path length
and per-axis peaks. The code is in the public face (``emgpost.results``), so an
exporter without a job record computes them exactly as the job does; this
module keeps the fit's own name for them.
"""

from __future__ import annotations

from emgpost.results import Metrics, demonstration, profile, reduction

__all__ = ["Metrics", "demonstration", "profile", "reduction"]
