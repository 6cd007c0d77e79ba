"""report.html: one static page per job, plots drawn here as inline SVG (no network, no plotting library).

Figures: the path coloured by stiffness inside its tolerance tube, in
projections (the paper's Fig. 10); position, velocity and acceleration per
axis before (numerical derivatives of the demonstration) and after (the
spline) (Fig. 11); σ and ρ over time; every constraint's margin over time;
the demonstration's orientation when it has one; and the manifest's metrics.

Each figure is kept as drawing primitives, so the same figure renders to SVG
for the page and to a PNG (``Figure.png()``, a small rasteriser of the same
primitives, text left out) for the tests and for anyone who wants images.
"""

from __future__ import annotations

import html
import json
import logging
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic

log = logging.getLogger("emgpost.report")

MAX_POINTS = 1500
MAX_DISCS = 700
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf")
DEMO = "#8a8a8a"
TUBE = "#cfe3f5"
# viridis at 0, .25, .5, .75, 1
_CMAP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64)


def colormap(v: np.ndarray) -> np.ndarray:
    """Viridis-like RGB (n, 3) uint8 for values in [0, 1]."""
    v = np.clip(np.nan_to_num(np.asarray(v, dtype=np.float64), nan=0.0), 0, 1) * (len(_CMAP) - 1)
    i = np.minimum(v.astype(int), len(_CMAP) - 2)
    f = (v - i)[:, None]
    return np.round(_CMAP[i] * (1 - f) + _CMAP[i + 1] * f).astype(np.uint8)


def _hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


def _rgb(color: str) -> tuple[int, int, int]:
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round tick values covering [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(1, n)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    start = math.ceil(lo / step - 1e-9) * step
    ticks = []
    v = start
    while v <= hi + 1e-9 * step:
        ticks.append(0.0 if abs(v) < 1e-12 * step else v)
        v += step
    return ticks


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _decimate(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_POINTS else np.unique(np.linspace(0, n - 1, MAX_POINTS).round().astype(int))


@dataclass(slots=True)
class Panel:
    """One set of axes with data-space primitives."""

    x0: float
    y0: float
    w: float
    h: float
    title: str = ""
    xlabel: str = ""
    ylabel: str = ""
    equal: bool = False
    items: list[tuple[Any, ...]] = field(default_factory=list)
    legend: list[tuple[str, str]] = field(default_factory=list)
    xlim: tuple[float, float] | None = None
    ylim: tuple[float, float] | None = None

    def line(self, x: Any, y: Any, color: str, width: float = 1.2, label: str | None = None, dash: str | None = None) -> None:
        """A polyline; NaN breaks it."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        self.items.append(("line", x, y, color, width, dash))
        if label:
            self.legend.append((label, color))

    def colored(self, x: Any, y: Any, value: Any, width: float = 2.2, label: str | None = None) -> None:
        """A polyline coloured by ``value`` in [0, 1] (viridis)."""
        self.items.append(("colored", np.asarray(x, float), np.asarray(y, float), np.asarray(value, float), width))
        if label:
            self.legend.append((label, _hex(colormap(np.array([0.6]))[0])))

    def discs(self, x: Any, y: Any, r: Any, color: str, label: str | None = None) -> None:
        """Filled circles of data radius ``r`` (for an equal-aspect panel)."""
        self.items.append(("discs", np.asarray(x, float), np.asarray(y, float), np.broadcast_to(np.asarray(r, float), np.shape(x)), color))
        if label:
            self.legend.append((label, color))

    def limits(self) -> tuple[float, float, float, float]:
        """Data limits (with a margin), equal scale if asked."""
        xs, ys = [], []
        for it in self.items:
            if it[0] == "discs":
                xs += [np.nanmin(it[1] - it[3]), np.nanmax(it[1] + it[3])]
                ys += [np.nanmin(it[2] - it[3]), np.nanmax(it[2] + it[3])]
            else:
                xs += [np.nanmin(it[1]), np.nanmax(it[1])]
                ys += [np.nanmin(it[2]), np.nanmax(it[2])]
        xa, xb = (min(xs), max(xs)) if xs else (0.0, 1.0)
        ya, yb = (min(ys), max(ys)) if ys else (0.0, 1.0)
        if self.xlim:
            xa, xb = self.xlim
        if self.ylim:
            ya, yb = self.ylim
        for lo, hi, axis in ((xa, xb, "x"), (ya, yb, "y")):
            if not hi > lo:
                pad = abs(lo) * 0.05 or 1.0
                if axis == "x":
                    xa, xb = lo - pad, hi + pad
                else:
                    ya, yb = lo - pad, hi + pad
        if not self.ylim:
            pad = 0.05 * (yb - ya)
            ya, yb = ya - pad, yb + pad
        if self.equal:
            sx, sy = (xb - xa) / self.w, (yb - ya) / self.h
            s = max(sx, sy)
            cx, cy = (xa + xb) / 2, (ya + yb) / 2
            xa, xb = cx - s * self.w / 2, cx + s * self.w / 2
            ya, yb = cy - s * self.h / 2, cy + s * self.h / 2
        return xa, xb, ya, yb

    def mapper(self) -> tuple[Any, Any, tuple[float, float, float, float]]:
        """Data → pixel functions."""
        xa, xb, ya, yb = self.limits()

        def px(x: np.ndarray) -> np.ndarray:
            return self.x0 + (x - xa) / (xb - xa) * self.w

        def py(y: np.ndarray) -> np.ndarray:
            return self.y0 + self.h - (y - ya) / (yb - ya) * self.h

        return px, py, (xa, xb, ya, yb)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) runs where ``mask`` is true."""
    idx = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(idx[::2].tolist(), idx[1::2].tolist(), strict=True))


class Figure:
    """A titled canvas of panels; renders to SVG and PNG."""

    def __init__(self, name: str, width: int, height: int, caption: str = "") -> None:
        self.name, self.width, self.height, self.caption = name, width, height, caption
        self.panels: list[Panel] = []
        self.colorbar: tuple[float, float, float, float, str] | None = None  # x, y, w, h, label

    def panel(self, x0: float, y0: float, w: float, h: float, **kw: Any) -> Panel:
        """Add a panel at pixel rectangle (x0, y0, w, h)."""
        p = Panel(x0, y0, w, h, **kw)
        self.panels.append(p)
        return p

    # -------------------------------------------------------------- SVG

    def svg(self) -> str:
        """Inline SVG text."""
        out = [(f'<svg xmlns="http://www.w3.org/2000/svg" class="fig" id="fig-{self.name}" width="{self.width}" height="{self.height}" '
                f'viewBox="0 0 {self.width} {self.height}" font-family="sans-serif" font-size="11">'),
               f'<rect width="{self.width}" height="{self.height}" fill="#ffffff"/>']
        for k, p in enumerate(self.panels):
            px, py, (xa, xb, ya, yb) = p.mapper()
            cid = f"clip-{self.name}-{k}"
            out.append(f'<clipPath id="{cid}"><rect x="{p.x0:.1f}" y="{p.y0:.1f}" width="{p.w:.1f}" height="{p.h:.1f}"/></clipPath>')
            out.append(f'<rect x="{p.x0:.1f}" y="{p.y0:.1f}" width="{p.w:.1f}" height="{p.h:.1f}" fill="#fcfcfc" stroke="#444" stroke-width="0.8"/>')
            for t in nice_ticks(xa, xb):
                x = float(px(np.array(t)))
                out.append(f'<line x1="{x:.1f}" y1="{p.y0:.1f}" x2="{x:.1f}" y2="{p.y0 + p.h:.1f}" stroke="#e4e4e4" stroke-width="0.6"/>')
                out.append(f'<text x="{x:.1f}" y="{p.y0 + p.h + 13:.1f}" text-anchor="middle">{_fmt(t)}</text>')
            for t in nice_ticks(ya, yb, 4):
                y = float(py(np.array(t)))
                out.append(f'<line x1="{p.x0:.1f}" y1="{y:.1f}" x2="{p.x0 + p.w:.1f}" y2="{y:.1f}" stroke="#e4e4e4" stroke-width="0.6"/>')
                out.append(f'<text x="{p.x0 - 4:.1f}" y="{y + 4:.1f}" text-anchor="end">{_fmt(t)}</text>')
            out.append(f'<g clip-path="url(#{cid})">')
            for it in p.items:
                out.extend(self._svg_item(it, px, py))
            out.append("</g>")
            if p.title:
                out.append(f'<text x="{p.x0 + p.w / 2:.1f}" y="{p.y0 - 6:.1f}" text-anchor="middle" font-weight="bold">{html.escape(p.title)}</text>')
            if p.xlabel:
                out.append(f'<text x="{p.x0 + p.w / 2:.1f}" y="{p.y0 + p.h + 27:.1f}" text-anchor="middle">{html.escape(p.xlabel)}</text>')
            if p.ylabel:
                cx, cy = p.x0 - 44, p.y0 + p.h / 2
                out.append(f'<text x="{cx:.1f}" y="{cy:.1f}" text-anchor="middle" transform="rotate(-90 {cx:.1f} {cy:.1f})">{html.escape(p.ylabel)}</text>')
            for j, (label, color) in enumerate(p.legend):
                lx, ly = p.x0 + 8, p.y0 + 14 + 14 * j
                out.append(f'<rect x="{lx:.1f}" y="{ly - 8:.1f}" width="14" height="8" fill="{color}"/>'
                           f'<text x="{lx + 18:.1f}" y="{ly:.1f}">{html.escape(label)}</text>')
        if self.colorbar:
            x, y, w, h, label = self.colorbar
            gid = f"grad-{self.name}"
            stops = "".join(f'<stop offset="{i / 4:.2f}" stop-color="{_hex(c)}"/>' for i, c in enumerate(_CMAP))
            out.append(f'<defs><linearGradient id="{gid}" x1="0" y1="1" x2="0" y2="0">{stops}</linearGradient></defs>')
            out.append(f'<rect x="{x}" y="{y}" width="{w}" height="{h}" fill="url(#{gid})" stroke="#444" stroke-width="0.6"/>')
            out.append(f'<text x="{x + w + 4}" y="{y + 8}">1</text><text x="{x + w + 4}" y="{y + h}">0</text>')
            out.append(f'<text x="{x + w / 2}" y="{y - 6}" text-anchor="middle">{html.escape(label)}</text>')
        out.append("</svg>")
        return "\n".join(out)

    @staticmethod
    def _svg_item(it: tuple[Any, ...], px: Any, py: Any) -> list[str]:
        kind = it[0]
        if kind == "line":
            _, x, y, color, width, dash = it
            keep = _decimate(len(x))
            x, y = x[keep], y[keep]
            ok = np.isfinite(x) & np.isfinite(y)
            parts = []
            d = f' stroke-dasharray="{dash}"' if dash else ""
            for a, b in _runs(ok):
                pts = " ".join(f"{u:.1f},{v:.1f}" for u, v in zip(px(x[a:b]), py(y[a:b]), strict=True))
                parts.append(f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="{width}" stroke-linejoin="round"{d}/>')
            return parts
        if kind == "colored":
            _, x, y, v, width = it
            keep = _decimate(len(x))
            x, y, v = x[keep], y[keep], v[keep]
            level = np.round(np.clip(np.nan_to_num(v), 0, 1) * 31).astype(int)
            parts = []
            start = 0
            for k in range(1, len(x) + 1):
                if k == len(x) or level[k] != level[start]:
                    seg = slice(start, min(k + 1, len(x)))
                    pts = " ".join(f"{u:.1f},{w:.1f}" for u, w in zip(px(x[seg]), py(y[seg]), strict=True))
                    color = _hex(colormap(np.array([level[start] / 31]))[0])
                    parts.append(f'<polyline points="{pts}" fill="none" stroke="{color}" stroke-width="{width}" stroke-linecap="round"/>')
                    start = k
            return parts
        _, x, y, r, color = it
        rx = np.abs(px(x + r) - px(x))
        return [f'<g fill="{color}">' + "".join(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="{c:.1f}"/>' for a, b, c in zip(px(x), py(y), rx, strict=True)) + "</g>"]

    # -------------------------------------------------------------- raster

    def raster(self) -> np.ndarray:
        """The figure as an (height, width, 3) uint8 image (text is not drawn)."""
        img = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        for p in self.panels:
            px, py, _ = p.mapper()
            x0, y0, x1, y1 = int(p.x0), int(p.y0), int(p.x0 + p.w), int(p.y0 + p.h)
            img[y0:y1, x0:x1] = 252
            clip = (x0, y0, x1, y1)
            for it in p.items:
                if it[0] == "line":
                    _, x, y, color, width, _dash = it
                    _raster_line(img, px(x), py(y), np.array(_rgb(color), np.uint8)[None, :], width, clip)
                elif it[0] == "colored":
                    _, x, y, v, width = it
                    _raster_line(img, px(x), py(y), colormap(v), width, clip)
                else:
                    _, x, y, r, color = it
                    _raster_discs(img, px(x), py(y), np.abs(px(x + r) - px(x)), np.array(_rgb(color), np.uint8), clip)
            img[y0:y1, [x0, x1 - 1]] = 68
            img[[y0, y1 - 1], x0:x1] = 68
        if self.colorbar:
            x, y, w, h, _ = self.colorbar
            img[int(y):int(y + h), int(x):int(x + w)] = colormap(np.linspace(1, 0, int(h)))[:, None, :]
        return img

    def png(self) -> bytes:
        """PNG bytes of ``raster()``."""
        return encode_png(self.raster())


def _raster_line(img: np.ndarray, x: np.ndarray, y: np.ndarray, colors: np.ndarray, width: float, clip: tuple[int, int, int, int]) -> None:
    n = len(x)
    if n < 2:
        return
    x0, y0, x1, y1 = clip
    xa, ya, xb, yb = x[:-1], y[:-1], x[1:], y[1:]
    ok = np.isfinite(xa) & np.isfinite(ya) & np.isfinite(xb) & np.isfinite(yb)
    steps = np.where(ok, np.ceil(np.maximum(np.abs(xb - xa), np.abs(yb - ya))).clip(1, 4 * (img.shape[0] + img.shape[1])), 0).astype(int)
    if steps.sum() == 0:
        return
    seg = np.repeat(np.arange(n - 1), steps)
    frac = (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
    xs = xa[seg] + (xb - xa)[seg] * frac
    ys = ya[seg] + (yb - ya)[seg] * frac
    col = colors[seg] if len(colors) == n else np.broadcast_to(colors[0], (len(seg), 3))
    half = max(0, round(width / 2 - 0.01))
    for dx in range(-half, half + 1):
        for dy in range(-half, half + 1):
            ix, iy = np.round(xs).astype(int) + dx, np.round(ys).astype(int) + dy
            inside = (ix >= x0) & (ix < x1) & (iy >= y0) & (iy < y1)
            img[iy[inside], ix[inside]] = col[inside]


def _raster_discs(img: np.ndarray, x: np.ndarray, y: np.ndarray, r: np.ndarray, color: np.ndarray, clip: tuple[int, int, int, int]) -> None:
    x0, y0, x1, y1 = clip
    for cx, cy, rr in zip(x, y, r, strict=True):
        if not (np.isfinite(cx) and np.isfinite(cy)):
            continue
        a, b = max(x0, int(cx - rr)), min(x1, int(cx + rr) + 1)
        c, d = max(y0, int(cy - rr)), min(y1, int(cy + rr) + 1)
        if a >= b or c >= d:
            continue
        gx, gy = np.meshgrid(np.arange(a, b), np.arange(c, d))
        m = (gx - cx) ** 2 + (gy - cy) ** 2 <= max(rr, 0.5) ** 2
        img[c:d, a:b][m] = color


def encode_png(img: np.ndarray) -> bytes:
    """A truecolour PNG of an (h, w, 3) uint8 array (stdlib zlib only)."""
    h, w, _ = img.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def decode_png(data: bytes) -> np.ndarray:
    """Inverse of ``encode_png`` (filter type 0 only), for tests."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    assert not rows[:, 0].any(), "unsupported PNG filter"
    return rows[:, 1:].reshape(h, w, 3)


# ------------------------------------------------------------------ the figures


def _margins(result: Any, host: Any) -> tuple[list[tuple[str, np.ndarray, np.ndarray]], str]:
    """(label, t, margin [m]) per constraint block, recomputed from the constraint set when the host is given."""
    traj = result.trajectory
    demo = traj.demo
    e = np.asarray(traj.spline(traj.u)) - np.asarray(demo.q)
    m = result.manifest
    if host is not None:
        try:
            cset = host.registry.get("constraint", m["constraints"]["set"])
            rows = cset.rows(demo, traj.u, traj.tolerance, m.get("options", {}).get("constraint_options", {}))
            out = [(b.label, np.asarray(demo.t)[b.samples], b.margin(e)) for b in rows.blocks if len(b.samples)]
            if out:
                return out, f"constraint set {m['constraints']['set']!r}, exact cones, every sample"
        except Exception as exc:  # noqa: BLE001 - a report never fails a job; fall back to the distance margin
            log.debug("report: constraint margins fall back to the distance margin: %s", exc)
    return [("ρ − |error|", np.asarray(demo.t), np.asarray(traj.tolerance.rho) - np.linalg.norm(e, axis=1))], "distance to the demonstration below ρ"


def _orientation_margin(traj: Any) -> tuple[str, np.ndarray, np.ndarray] | None:
    """Orientation box margin [rad] per sample: ρ_orientation − max |fitted − demonstrated| over roll, pitch, yaw."""
    try:
        err = np.asarray(traj.orientation(np.asarray(traj.u))) - _demo_rpy(traj)
        return "orientation box", np.asarray(traj.demo.t), np.asarray(traj.orientation_tolerance) - np.abs(err).max(axis=1)
    except Exception:  # noqa: BLE001 - the report never fails a job
        return None


def figures(result: Any, host: Any = None) -> list[Figure]:
    """Every figure of the report for a ``JobResult``."""
    traj = result.trajectory
    demo = traj.demo
    t = np.asarray(demo.t)
    q = np.asarray(demo.q)
    axes = list(traj.axes)
    unit = traj.units
    scale, su = (1e3, "mm") if unit == "m" else (1.0, unit)
    sigma = np.asarray(demo.sigma) if demo.sigma is not None else None
    rho = np.asarray(traj.tolerance.rho)
    if sigma is None or np.isnan(sigma).any():  # from sEMG, or σ unknown somewhere: the stiffness the tolerance came from
        lo, hi = result.manifest["tolerance"]["rho_min_m"], result.manifest["tolerance"]["rho_max_m"]
        used = np.clip((hi - rho) / (hi - lo), 0, 1) if hi > lo else np.zeros_like(rho)
        sigma = used if sigma is None else np.where(np.isnan(sigma), used, sigma)
    m_pts = min(4000, max(200, 4 * len(t)))
    ug = np.linspace(0.0, 1.0, m_pts)
    s_u = np.asarray(traj.spline(ug))  # the path, whatever the time law
    sig_u = np.interp(ug, np.asarray(traj.u), sigma)
    tt = np.linspace(traj.t0, traj.t1, m_pts)  # robot time (the time law's)
    s_t = np.asarray(traj.position(tt))
    law = getattr(getattr(traj, "law", None), "name", "demo") or "demo"
    figs = []

    # 1 — path, tolerance tube, stiffness colour
    pairs = [(0, 1), (0, 2)] if len(axes) >= 3 else [(0, 1)] if len(axes) == 2 else []
    if pairs:
        f = Figure("path", 40 + 400 * len(pairs) + 70, 420, "The fitted path coloured by stiffness σ, the demonstration (grey) and its "
                   "tolerance tube (discs of radius ρ around every demonstrated sample: the exact projection of the ball tube).")
        sub = np.unique(np.linspace(0, len(t) - 1, min(len(t), MAX_DISCS)).round().astype(int))
        for k, (a, b) in enumerate(pairs):
            p = f.panel(70 + 400 * k, 30, 320, 320, title=f"{axes[a]}–{axes[b]} projection", xlabel=f"{axes[a]} [{su}]",
                        ylabel=f"{axes[b]} [{su}]", equal=True)
            p.discs(q[sub, a] * scale, q[sub, b] * scale, rho[sub] * scale, TUBE, label="tolerance tube")
            p.line(q[:, a] * scale, q[:, b] * scale, DEMO, 0.8, label="demonstration")
            p.colored(s_u[:, a] * scale, s_u[:, b] * scale, sig_u, label="fitted (colour: σ)")
        f.colorbar = (f.width - 50, 60, 14, 260, "σ")
        figs.append(f)

    # 2 — position / velocity / acceleration per axis, before and after
    d = len(axes)
    cw = 300
    f = Figure("kinematics", 80 + cw * d + 20 * (d - 1) + 20, 3 * 190 + 40, "Position, velocity and acceleration per axis: the "
               "demonstration's numerical derivatives (grey, before) and the fitted spline (colour, after)"
               + ("." if law == "demo" else f", run by the {law} time law (its own time axis, {traj.duration:.2f} s)."))
    v_demo = np.gradient(q, t, axis=0)
    a_demo = np.gradient(v_demo, t, axis=0)
    after = (s_t, np.asarray(traj.velocity(tt)), np.asarray(traj.acceleration(tt)))
    before = (q, v_demo, a_demo)
    names = ("position", "velocity", "acceleration")
    units = (su, f"{su}/s", f"{su}/s²")
    for r in range(3):
        for c in range(d):
            p = f.panel(80 + c * (cw + 20), 30 + r * 190, cw, 140, title=f"{names[r]} {axes[c]}", ylabel=f"[{units[r]}]" if c == 0 else "",
                        xlabel="t [s]" if r == 2 else "")
            p.line(t, before[r][:, c] * scale, DEMO if r == 0 else "#b8b8b8", 0.8, label="before" if r == c == 0 else None)
            p.line(tt, after[r][:, c] * scale, PALETTE[c % len(PALETTE)], 1.4, label="after" if r == c == 0 else None)
            if r > 0:  # the raw derivatives are noisy; keep the fitted curve readable
                lo, hi = np.nanmin(after[r][:, c]) * scale, np.nanmax(after[r][:, c]) * scale
                span = hi - lo or 1.0
                p.ylim = (lo - 0.6 * span, hi + 0.6 * span)
    figs.append(f)

    # 3 — stiffness and tolerance over time
    f = Figure("stiffness", 820, 420, "Stiffness σ over time and the tolerance ρ it maps to.")
    p = f.panel(80, 30, 700, 140, title="stiffness σ", ylabel="σ")
    p.ylim = (-0.05, 1.05)
    p.line(t, sigma, PALETTE[0], 1.2)
    p = f.panel(80, 230, 700, 140, title=f"tolerance ρ ({result.manifest['tolerance']['mapper']})", ylabel=f"ρ [{su}]", xlabel="t [s]")
    p.line(t, rho * scale, PALETTE[1], 1.2)
    figs.append(f)

    # 4 — constraint margins
    blocks, how = _margins(result, host)
    ori_block = None
    if getattr(traj, "orientation", None) is not None and getattr(traj, "orientation_tolerance", None) is not None:
        ori_block = _orientation_margin(traj)
    panels = [("constraint margins", f"margin [{su}]", blocks, scale)]
    if ori_block is not None:
        panels.append(("orientation margin", "margin [°]", [ori_block], 180 / math.pi))
    f = Figure("margins", 820, 60 + 230 * len(panels), f"Margin of every constraint over time ({how}); ≥ 0 is inside, the dashed line is 0.")
    for j, (title, ylabel, blist, factor) in enumerate(panels):
        p = f.panel(80, 30 + 230 * j, 700, 180, title=title, ylabel=ylabel, xlabel="t [s]")
        p.line([t[0], t[-1]], [0.0, 0.0], "#d62728", 1.0, dash="4 3")
        for k, (label, bt, bm) in enumerate(blist):
            order = np.argsort(bt)
            bt, bm = bt[order], bm[order]
            gap = np.concatenate([[False], np.diff(bt) > 1.5 * float(np.median(np.diff(t)))])
            xs = np.insert(bt, np.flatnonzero(gap), np.nan)
            ys = np.insert(bm * factor, np.flatnonzero(gap), np.nan)
            p.line(xs, ys, PALETTE[(k + 2 + 3 * j) % len(PALETTE)], 1.0, label=label)
    figs.append(f)

    # 5 — orientation with its bounds (fitted), or the demonstration's orientation only
    if demo.quat is not None:
        figs.append(_orientation_figure(traj, t))
    return figs


def _demo_rpy(traj: Any) -> np.ndarray:
    """The demonstration's local roll-pitch-yaw [rad] as the orientation fit sees it (or plain RPY)."""
    try:
        from emgpost import orientation

        return np.asarray(orientation.local_rpy(np.asarray(traj.demo.quat), np.asarray(traj.demo.t), "report")[0])
    except Exception:  # noqa: BLE001 - an older build without the orientation module: absolute RPY
        x, y, z, w = np.asarray(traj.demo.quat).T
        return np.unwrap(np.column_stack([
            np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            np.arcsin(np.clip(2 * (w * y - z * x), -1, 1)),
            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
        ]), axis=0)


def _orientation_figure(traj: Any, t: np.ndarray) -> Figure:
    rpy = np.degrees(_demo_rpy(traj))
    fitted = getattr(traj, "orientation", None)
    tol = getattr(traj, "orientation_tolerance", None)
    if fitted is not None and tol is not None:
        caption = ("Orientation (local roll, pitch, yaw about the mean orientation): the demonstration (grey), its bounds "
                   "± ρ_orientation (dashed) and the fitted orientation (colour).")
    else:
        caption = "Orientation of the demonstration (local roll, pitch, yaw); it was not fitted in this job."
    f = Figure("orientation", 820, 3 * 170 + 40, caption)
    fit_deg = np.degrees(np.asarray(fitted(np.asarray(traj.u)))) if fitted is not None else None
    for k, name in enumerate(("roll", "pitch", "yaw")):
        p = f.panel(80, 30 + 170 * k, 700, 120, title=name, ylabel="[°]", xlabel="t [s]" if k == 2 else "")
        p.line(t, rpy[:, k], DEMO, 0.8, label="demonstration" if k == 0 else None)
        if fit_deg is not None and tol is not None:
            band = np.degrees(np.asarray(tol))
            p.line(t, rpy[:, k] + band, "#555555", 0.8, dash="4 3", label="bounds" if k == 0 else None)
            p.line(t, rpy[:, k] - band, "#555555", 0.8, dash="4 3")
            p.line(t, fit_deg[:, k], PALETTE[k], 1.4, label="fitted" if k == 0 else None)
    return f


# ------------------------------------------------------------------ the page


def _table(title: str, rows: list[tuple[str, Any]]) -> str:
    body = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_cell(v))}</td></tr>" for k, v in rows)
    return f"<section><h2>{html.escape(title)}</h2><table>{body}</table></section>"


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return "" if v is None else str(v)


def metrics_tables(m: dict[str, Any]) -> str:
    """The manifest's key numbers as HTML tables."""
    inp, s, sol, c, v = m["input"], m["search"], m["solver"], m["cost"], m["verification"]
    parts = [
        _table("Input", [("file", inp["name"]), ("reader", inp["reader"]), ("samples", inp["samples"]),
                         ("duration [s]", inp["duration_s"]), ("axes", ", ".join(inp["axes"])), ("sha256", inp["sha256"])]),
        _table("Fit", [("constraint set", m["constraints"]["set"]), ("solver", sol["name"]), ("status", sol["status"]),
                       ("iterations", sol["iterations"]), ("strategy", sol.get("strategy")), ("N", s["N"]),
                       ("control points", s["control_points"]), ("N search", f"{s['method']}, {s['solves']} solves"),
                       ("λ", m["smoothing"]["lambda"]), ("μ [s⁴]", m["smoothing"]["mu_s4"]), ("J1", c["J1"]), ("J2", c["J2"]), ("J", c["J"])]),
        _table("Tolerance", [("mapper", m["tolerance"]["mapper"]), ("ρ_min [m]", m["tolerance"]["rho_min_m"]),
                             ("ρ_max [m]", m["tolerance"]["rho_max_m"]), ("ρ used", f"{m['tolerance']['rho_used_min']:.4g} … {m['tolerance']['rho_used_max']:.4g} m"),
                             ("stiffness from", m["stiffness"].get("source"))]),
        _table("Verification", [("passed", v["passed"]), ("samples checked", v["samples_checked"]),
                                ("worst margin [mm]", v["worst_margin"] * 1e3)]
               + [(f"{k} [mm]", f"{w['margin'] * 1e3:.4f} at t = {w['t']:.3f} s") for k, w in v["worst_by_constraint"].items()]
               + [("max |error| [mm]", v["max_error_norm"] * 1e3)]),
        *([_table("Orientation", [(k, v) for k, v in m["orientation"].items() if not isinstance(v, (dict, list))])]
          if isinstance(m.get("orientation"), dict) else []),
        *([_table("Time law", [(k, v) for k, v in m["time_law"].items() if not isinstance(v, (dict, list))])]
          if isinstance(m.get("time_law"), dict) else []),
        _table("Timing [s]", list(m.get("timing_s", {}).items())),
    ]
    notes = [*m["constraints"].get("notes", []), *m["tolerance"].get("notes", []), *m["stiffness"].get("notes", []),
             *m["solver"].get("approximation", []), *m["solver"].get("notes", [])]
    if notes:
        parts.append("<section><h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(str(n))}</li>" for n in notes) + "</ul></section>")
    return "\n".join(parts)


CSS = """body{font-family:sans-serif;margin:1.5em;color:#222;max-width:1400px}h1{font-size:1.4em}h2{font-size:1.1em;margin-top:1.2em}
figure{margin:1em 0}figcaption{color:#555;font-size:.9em;max-width:900px}table{border-collapse:collapse;font-size:.9em}
th,td{border:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}th{background:#f4f4f4;font-weight:normal}
.tables{display:flex;flex-wrap:wrap;gap:1.5em}svg{max-width:100%;height:auto}"""


def render(result: Any, host: Any = None) -> str:
    """The report page as HTML text."""
    m = result.manifest
    figs = figures(result, host)
    v = m["verification"]
    head = (f"{html.escape(m['input']['name'])}: N = {m['search']['N']}, {html.escape(m['constraints']['set'])}/"
            f"{html.escape(m['solver']['name'])}, worst margin {v['worst_margin'] * 1e3:.4f} mm "
            f"({'verified' if v['passed'] else 'FAILED'})")
    body = "\n".join(f'<figure>{f.svg()}<figcaption>{html.escape(f.caption)}</figcaption></figure>' for f in figs)
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>emgpost report: {html.escape(m["input"]["name"])}</title>'
            f"<style>{CSS}</style></head><body><h1>{head}</h1>\n{body}\n<div class=\"tables\">{metrics_tables(m)}</div>"
            f"<p><small>emgpost {html.escape(str(m.get('emgpost_version')))}; static page, no network needed.</small></p></body></html>\n")


def write_report(result: Any, path: str | Path, *, host: Any = None, png_dir: str | Path | None = None) -> Path:
    """Write ``report.html`` for a ``JobResult`` atomically; with ``png_dir`` also ``<figure>.png`` for each figure."""
    path = Path(path)
    atomic.write_text(path, render(result, host))
    if png_dir is not None:
        d = Path(png_dir)
        d.mkdir(parents=True, exist_ok=True)
        for f in figures(result, host):
            atomic.write_bytes(d / f"{f.name}.png", f.png())
    return path
