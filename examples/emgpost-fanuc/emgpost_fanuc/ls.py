"""Fanuc TP program in ASCII ``.LS``: ``/MN`` motion lines and ``/POS`` points.

Via points: Douglas-Peucker on the fitted trajectory sampled at 100 Hz, with
each sample's own tolerance: a straight segment between kept points stays
within ``chord`` × ρ (default 0.5) of every sample it replaces, so the
controller's rounding (CNT) has the rest of ρ. Units: mm, deg, mm/sec.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic
from emgpost.errors import ExportError, UsageError
from emgpost.orientation import quat_to_rpy
from emgpost.types import ExporterCapabilities

DOWN_WPR = (180.0, 0.0, 0.0)  # tool z down, when the demonstration taught no orientation


def simplify(points: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Indices kept by Douglas-Peucker with a per-point tolerance (iterative, no recursion)."""
    keep = np.zeros(len(points), bool)
    keep[[0, -1]] = True
    stack = [(0, len(points) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        seg = points[b] - points[a]
        rel = points[a + 1 : b] - points[a]
        length2 = float(seg @ seg)
        if length2 > 0:
            along = np.clip(rel @ seg / length2, 0, 1)
            dist = np.linalg.norm(rel - along[:, None] * seg, axis=1)
        else:
            dist = np.linalg.norm(rel, axis=1)
        k = int(np.argmax(dist - tol[a + 1 : b]))
        if dist[k] > tol[a + 1 + k]:
            m = a + 1 + k
            keep[m] = True
            stack += [(a, m), (m, b)]
    return np.flatnonzero(keep)


class FanucLsExporter:
    """``<name>.LS`` with one ``L P[i] <speed>mm/sec CNT<c>`` line per via point."""

    name = "fanuc-ls"
    capabilities = ExporterCapabilities(outputs=("*.LS",), kinds=("cartesian",), description="Fanuc TP ASCII program (mm, deg)")

    def export(self, trajectory: Any, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write the program; options: program (name), speed (mm/sec, 100), uframe (0), utool (1), chord (0.5)."""
        if trajectory.kind != "cartesian" or trajectory.spline.coef.shape[1] != 3:
            raise ExportError("fanuc-ls writes Cartesian 3-D paths; this trajectory is "
                              f"{trajectory.kind} with {trajectory.spline.coef.shape[1]} axes")
        prog = str(options.get("program", re.sub(r"[^A-Z0-9_]", "_", str(trajectory.info.get("job", "EMGPOST")).upper())))[:36]
        speed = float(options.get("speed", 100.0))
        chord = float(options.get("chord", 0.5))
        if not speed > 0 or not 0 < chord <= 1:
            raise UsageError(f"fanuc-ls: speed must be > 0 mm/sec and 0 < chord <= 1, got {speed}, {chord}")
        t = trajectory.times(100.0)
        pos = trajectory.position(t) * 1000.0  # m → mm
        rho = trajectory.tolerance_at(t)
        idx = simplify(pos, chord * rho * 1000.0)
        quat = trajectory.quaternion(t[idx])
        wpr = np.degrees(quat_to_rpy(quat)) if quat is not None else np.tile(DOWN_WPR, (len(idx), 1))
        lo, hi = float(trajectory.tolerance.rho.min()), float(trajectory.tolerance.rho.max())
        cnt = np.clip(np.rint(30 + 70 * (rho[idx] - lo) / max(hi - lo, 1e-12)), 0, 100).astype(int)
        mn = [f"! emgpost {trajectory.info.get('emgpost_version', '')} from {trajectory.info.get('source', '')} ;",
              "! units: mm, deg, mm/sec ; CNT from the sEMG tolerance ;",
              f"! {len(idx)} via points of {len(t)} samples ;",
              f"UFRAME_NUM={int(options.get('uframe', 0))} ;", f"UTOOL_NUM={int(options.get('utool', 1))} ;",
              "J P[1] 20% FINE ;"]
        for i in range(1, len(idx)):
            term = "FINE" if i == len(idx) - 1 else f"CNT{cnt[i]}"
            mn.append(f"L P[{i + 1}] {speed:g}mm/sec {term} ;")
        lines = [f"/PROG  {prog}", "/ATTR", "OWNER\t\t= MNEDITOR;", f'COMMENT\t\t= "emgpost {len(idx)} pts";',
                 "PROTECT\t\t= READ_WRITE;", "DEFAULT_GROUP\t= 1,*,*,*,*;", "/MN"]
        lines += [f"{k + 1:4d}:  {ln}" for k, ln in enumerate(mn)]
        lines.append("/POS")
        for i, (p, a) in enumerate(zip(pos[idx], wpr, strict=True)):
            lines += [f"P[{i + 1}]{{", "   GP1:", f"\tUF : {int(options.get('uframe', 0))}, UT : {int(options.get('utool', 1))},\t\tCONFIG : 'N U T, 0, 0, 0',",
                      f"\tX = {p[0]:10.3f}  mm,\tY = {p[1]:10.3f}  mm,\tZ = {p[2]:10.3f}  mm,",
                      f"\tW = {a[0]:10.3f} deg,\tP = {a[1]:10.3f} deg,\tR = {a[2]:10.3f} deg", "};"]
        lines.append("/END")
        path = out_dir / f"{prog}.LS"
        atomic.write_text(path, "\n".join(lines) + "\n")
        return [path]
