"""report.html: matplotlib figures (Agg, SVG output, inline) and the metrics tables (the paper's Tables II and III).

Everything numeric comes from what the job already has (``Trajectory.job``, an ``emgpost.results.JobRecord``):
its metrics and costs, the verification's per-sample margins, the program certificates. Without a job record
(an exporter called on its own, e.g. by the contract tests) the margins are computed once from the constraint
rows the trajectory carries and the metrics with ``emgpost.results.Metrics``, the job's own code; the page
says which. Like every plugin, it imports only emgpost's public face.

Every text that comes from the input (file, axis and topic names, notes) is HTML-escaped, and ``$`` is
escaped before matplotlib sees it (no mathtext from the input).
"""

from __future__ import annotations

import dataclasses
import html
import io
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic
from emgpost.errors import UsageError
from emgpost.results import JobRecord, Metrics
from emgpost_report import layout, profiles
from emgpost_report.draw import DEMO, FIT, LIMIT, MAX_POINTS, TUBE, envelope
from emgpost_report.draw import keep as _keep
from emgpost_report.draw import label as _mpl

MAX_DISCS = 250  # tolerance discs per projection


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _flag(options: Mapping[str, Any], key: str) -> bool:
    v = options.get(key, False)
    if isinstance(v, str):  # the words emgpost_report declares (FLAG_WORDS), in lower case as declared
        if v in ("1", "true", "yes", "on"):
            return True
        if v in ("0", "false", "no", "off", ""):
            return False
    elif isinstance(v, bool) or v in (0, 1):  # as declared (emgpost_report: sensitivity)
        return bool(v)
    raise UsageError(f"report: {key} must be true or false, got {v!r}")


# ------------------------------------------------------------------ figures


class _Figures:
    """matplotlib figures rendered to inline SVG, each with its own id salt (ids stay unique on the page)."""

    def __init__(self) -> None:
        self.items: list[tuple[str, str, str]] = []  # (name, svg, caption)
        self.grids: dict[int, tuple[Any, float]] = {}  # id(figure): (its panels, inches kept free on the right)

    def figure(
        self, nrows: int, ncols: int, size: tuple[float, float], *, right: float = 0.0, **kw: Any
    ) -> tuple[Any, Any]:
        # matplotlib.figure.Figure with the Agg canvas, not pyplot: no global backend or figure registry is touched
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
        # titles at the top of their panels: left to matplotlib, each title's place is worked out at the draw from
        # every panel's tick labels; the margins (emgpost_report.layout) leave them room instead
        with matplotlib.rc_context({"axes.titley": 1.0}):
            grid = fig.subplots(nrows, ncols, squeeze=False, **kw)
        self.grids[id(fig)] = (grid, right)
        return fig, grid

    def add(self, name: str, fig: Any, caption: str, side: Any = None) -> None:
        """Lay ``fig`` out (``side``: a colorbar's axes, beside the panels) and keep it as inline SVG."""
        import matplotlib

        grid, right = self.grids.pop(id(fig))
        layout.arrange(fig, grid, right=right, side=side)
        buf = io.StringIO()
        with matplotlib.rc_context({"svg.hashsalt": f"emgpost-report-{name}", "svg.fonttype": "none"}):
            fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
        svg = buf.getvalue()
        svg = svg[svg.index("<svg") :]  # no XML prolog or DOCTYPE inside HTML
        svg = re.sub(r"\s*<metadata>.*?</metadata>", "", svg, count=1, flags=re.DOTALL)  # RDF boilerplate
        # matplotlib numbers its elements per figure (figure_1, axes_1, …): prefix every id and reference with the
        # figure's name, so ids are unique on the page and no figure's clip path or marker points into another
        svg = re.sub(r'(\sid=")([^"]+)"', rf'\1{name}-\2"', svg)
        svg = re.sub(r'(url\(#|href="#)([^")]+)', rf"\1{name}-\2", svg)
        svg = svg.replace("<svg ", f'<svg id="fig-{name}" class="fig" role="img" ', 1)
        self.items.append((name, svg, caption))


def _sigma_used(traj: Any, job: JobRecord | None) -> np.ndarray:
    """σ as the tolerance used it: the demonstration's, or (from sEMG, or unknown) recovered from ρ."""
    demo = traj.demo
    rho = np.asarray(traj.tolerance.rho)
    job_sigma = getattr(traj, "sigma", None)  # the σ the job used, from sEMG too (NaN where unknown)
    sigma = (
        np.asarray(job_sigma if job_sigma is not None else demo.sigma, dtype=float)
        if (job_sigma is not None or demo.sigma is not None)
        else None
    )
    if sigma is None or np.isnan(sigma).any():
        lo, hi = float(rho.min()), float(rho.max())
        if job is not None:
            lo, hi = job.rho_range
        used = np.clip((hi - rho) / (hi - lo), 0, 1) if hi > lo else np.zeros_like(rho)
        sigma = used if sigma is None else np.where(np.isnan(sigma), used, sigma)
    return sigma


def runs_by_level(pts: np.ndarray, level: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """(one polyline per level, the levels): segment i (``pts[i]`` to ``pts[i + 1]``) has ``level[i]``; the runs of
    equal level are the polyline's pieces, NaN rows between them."""
    cuts = np.flatnonzero(np.diff(level)) + 1
    starts, ends = np.concatenate([[0], cuts]), np.concatenate([cuts, [len(level)]])
    gap = np.full((1, pts.shape[1]), np.nan)
    pieces: dict[int, list[np.ndarray]] = {}
    for i, j in zip(starts.tolist(), ends.tolist(), strict=True):
        pieces.setdefault(int(level[i]), []).extend((pts[i : j + 1], gap))
    levels = sorted(pieces)
    return [np.concatenate(pieces[v][:-1]) for v in levels], np.array(levels, dtype=int)


def _path_figure(figs: _Figures, traj: Any, sigma: np.ndarray, scale: float, su: str) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as Outline

    axes = list(traj.axes)
    pairs = [(0, 1), (0, 2), (1, 2)] if len(axes) >= 3 else [(0, 1)] if len(axes) == 2 else []
    if not pairs:
        return
    q = np.asarray(traj.demo.q) * scale
    rho = np.asarray(traj.tolerance.rho) * scale
    ug = np.linspace(0.0, 1.0, MAX_POINTS)
    s = np.asarray(traj.spline(ug)) * scale
    sig = np.interp(ug, np.asarray(traj.u), sigma)
    fig, ax = figs.figure(1, len(pairs), (4.6 * len(pairs) + 0.9, 4.6), right=1.0)
    sub = _keep(len(q), MAX_DISCS)
    line = None
    for k, (a, b) in enumerate(pairs):
        p = ax[0, k]
        # the discs as one outline (their union: each circle runs the same way round, the fill rule is nonzero),
        # drawn as one SVG path instead of a path and a transform per disc
        circle = Outline.unit_circle()
        unit, codes = np.asarray(circle.vertices), np.tile(np.asarray(circle.codes), len(sub))
        verts = unit[None, :, :] * rho[sub, None, None] + np.column_stack([q[sub, a], q[sub, b]])[:, None]
        # add_artist, not add_patch: the limits are set below, and add_patch's would walk every curve in Python
        p.add_artist(PathPatch(Outline(verts.reshape(-1, 2), codes), facecolor=TUBE, edgecolor="none", lw=0))
        keep = _keep(len(q))
        p.plot(q[keep, a], q[keep, b], color=DEMO, lw=0.8, label="demonstration")
        pts = np.column_stack([s[:, a], s[:, b]])
        # one SVG path per colour (σ in 32 levels), its runs of consecutive segments as subpaths (NaN breaks the
        # line): at most 32 paths instead of one per run (hundreds) or per segment
        level = np.round(np.clip(np.nan_to_num(0.5 * (sig[:-1] + sig[1:])), 0, 1) * 31).astype(int)
        runs, colours = runs_by_level(pts, level)
        line = LineCollection(
            runs,
            array=colours / 31.0,
            cmap="viridis",
            linewidths=2.0,
            label="fitted (colour: σ)",
            capstyle="round",
            joinstyle="round",
        )
        line.set_clim(0.0, 1.0)
        p.add_collection(line)
        pad = float(rho.max())
        p.set_xlim(min(q[:, a].min(), s[:, a].min()) - pad, max(q[:, a].max(), s[:, a].max()) + pad)
        p.set_ylim(min(q[:, b].min(), s[:, b].min()) - pad, max(q[:, b].max(), s[:, b].max()) + pad)
        p.set_aspect("equal", adjustable="box")
        p.set_title(_mpl(f"{axes[a]}–{axes[b]} projection"))
        p.set_xlabel(_mpl(f"{axes[a]} [{su}]"))
        p.set_ylabel(_mpl(f"{axes[b]} [{su}]"))
        p.grid(True, lw=0.4, alpha=0.5)
        if k == 0:
            from matplotlib.patches import Patch

            handles, labels = p.get_legend_handles_labels()
            p.legend([Patch(color=TUBE), *handles], ["tolerance tube (ρ)", *labels], loc="best", fontsize="small")
    cb = fig.colorbar(line, cax=fig.add_axes((0.9, 0.1, 0.02, 0.8)), label="stiffness σ")
    cb.solids.set_rasterized(False)  # vector, not an embedded PNG
    figs.add(
        "path",
        fig,
        "The fitted path coloured by stiffness σ, the demonstration (grey) and its tolerance tube (discs of "
        "radius ρ around the demonstrated samples: the exact projection of the ball tube; at most "
        f"{MAX_DISCS} discs drawn).",
        side=cb.ax,
    )


def _kinematics_figure(figs: _Figures, traj: Any, scale: float, su: str) -> None:
    demo = traj.demo
    t, q = np.asarray(demo.t), np.asarray(demo.q)
    v_demo = np.gradient(q, t, axis=0)
    a_demo = np.gradient(v_demo, t, axis=0)
    tt = traj.times((demo.n - 1) / demo.duration)
    before = (np.linalg.norm(v_demo, axis=1), np.linalg.norm(a_demo, axis=1))
    after = (
        np.linalg.norm(np.asarray(traj.velocity(tt)), axis=1),
        np.linalg.norm(np.asarray(traj.acceleration(tt)), axis=1),
    )
    law = traj.time_law.name
    # no shared y scale: at 1 kHz the demonstration's second difference is mostly sensor noise (≈100 m/s² against
    # the fit's few m/s²), and on a shared axis the fit's panel would be a flat line at 0; the peaks are in the titles
    fig, ax = figs.figure(2, 2, (11.0, 6.2), sharex=law == "demo")
    ka = _keep(len(tt))
    clock = "" if law == "demo" else ", " + _mpl(law) + " time law"
    for r, (what, unit) in enumerate((("speed", f"{su}/s"), ("acceleration", f"{su}/s²"))):
        tb, lo, hi = envelope(t, before[r] * scale)
        ax[r, 0].fill_between(tb, lo, hi, color=DEMO, lw=0.4, edgecolor=DEMO)
        ax[r, 1].plot(tt[ka], after[r][ka] * scale, color=FIT, lw=1.2)
        peak_b, peak_a = float(before[r].max()) * scale, float(after[r].max()) * scale
        ax[r, 0].set_title(
            f"{what} before (demonstration, numerical derivative)\npeak {peak_b:.4g} {unit}", fontsize="medium"
        )
        ax[r, 1].set_title(f"{what} after (fitted spline{clock})\npeak {peak_a:.4g} {unit}", fontsize="medium")
        for c in (0, 1):
            ax[r, c].set_ylabel(_mpl(f"|{what}| [{unit}]"))
            ax[r, c].grid(True, lw=0.4, alpha=0.5)
            ax[r, c].set_ylim(bottom=0.0)
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 1].set_xlabel("t [s]")
    figs.add(
        "kinematics",
        fig,
        "Norm of velocity and acceleration, before (the demonstration by numerical differentiation, "
        "unfiltered; drawn as the band from its smallest to its largest value in each of 1000 time bins, so its "
        "peaks show) and after (the fit). Each panel has its own y scale: compare the peaks in the titles "
        "(and Table II), not the heights of the curves.",
    )


def _stiffness_figure(figs: _Figures, traj: Any, sigma: np.ndarray, scale: float, su: str, mapper: str) -> None:
    t = np.asarray(traj.demo.t)
    k = _keep(len(t))
    fig, ax = figs.figure(2, 1, (11.0, 4.6), sharex=True)
    ax[0, 0].plot(t[k], sigma[k], color="#1f77b4", lw=1.0)
    ax[0, 0].set_ylim(-0.05, 1.05)
    ax[0, 0].set_ylabel("σ")
    ax[0, 0].set_title("stiffness σ", fontsize="medium")
    ax[1, 0].plot(t[k], np.asarray(traj.tolerance.rho)[k] * scale, color="#d62728", lw=1.0)
    ax[1, 0].set_ylabel(f"ρ [{su}]")
    ax[1, 0].set_title(_mpl(f"tolerance ρ (mapper {mapper})"), fontsize="medium")
    ax[1, 0].set_xlabel("t [s]")
    for a in ax[:, 0]:
        a.grid(True, lw=0.4, alpha=0.5)
    figs.add("stiffness", fig, "Stiffness σ over time and the tolerance ρ it maps to.")


def _margin_blocks(
    traj: Any, fitted: np.ndarray
) -> tuple[list[tuple[str, np.ndarray, np.ndarray]], list[tuple[str, np.ndarray, np.ndarray]], str]:
    """(position blocks, orientation blocks, where they come from): the verification's own, else computed once."""
    job: JobRecord | None = traj.job
    if job is not None and job.position.verification.margins:
        share = float(getattr(traj, "program_share", 0.0) or 0.0)
        held = f", held to {100 * (1 - share):g} % of each tolerance (program share)" if share > 0 else ""
        ori_margins = list(job.orientation.verification.margins) if job.orientation is not None else []
        return (
            list(job.position.verification.margins),
            ori_margins,
            (f"the verification's own per-sample margins: the rows the fit was checked against{held}"),
        )
    u = np.asarray(traj.u)
    e = fitted - np.asarray(traj.demo.q)
    pos = [(b.label, np.asarray(b.samples), b.margin(e)) for b in traj.constraints if len(b.samples)]
    ori: list[tuple[str, np.ndarray, np.ndarray]] = []
    if traj.orientation is not None and traj.orientation_target is not None:
        eo = np.asarray(traj.orientation(u)) - np.asarray(traj.orientation_target)
        ori = [(b.label, np.asarray(b.samples), b.margin(eo)) for b in traj.orientation_constraints if len(b.samples)]
    return pos, ori, "computed once from the trajectory's exact constraint rows (no job record)"


def _margins_figure(figs: _Figures, traj: Any, fitted: np.ndarray, scale: float, su: str) -> str:
    pos, ori, how = _margin_blocks(traj, fitted)
    t = np.asarray(traj.demo.t)
    panels = [("constraint margins", f"margin [{su}]", pos, scale)]
    if ori:
        panels.append(("orientation margins", "margin [°]", ori, 180 / math.pi))
    fig, ax = figs.figure(len(panels), 1, (11.0, 3.0 * len(panels) + 0.6), sharex=True)
    for j, (title, ylabel, blocks, factor) in enumerate(panels):
        p = ax[j, 0]
        p.axhline(0.0, color=LIMIT, lw=0.9, ls="--")
        for label, idx, m in blocks:
            order = np.argsort(idx, kind="stable")
            k = _keep(len(order))
            si, sm = np.asarray(idx)[order][k], np.asarray(m, dtype=float)[order][k] * factor
            gap = (
                np.flatnonzero(np.diff(si) > max(1, len(t) // MAX_POINTS + 1)) + 1
            )  # a block that skips samples: no line across
            p.plot(np.insert(t[si], gap, np.nan), np.insert(sm, gap, np.nan), lw=0.9, label=_mpl(label))
        p.set_title(title, fontsize="medium")
        p.set_ylabel(ylabel)
        p.grid(True, lw=0.4, alpha=0.5)
        if blocks:
            p.legend(loc="best", fontsize="small")
    ax[-1, 0].set_xlabel("t [s]")
    figs.add("margins", fig, f"Margin of every constraint over time ({how}); ≥ 0 is inside, the dashed line is 0.")
    return how


def _orientation_figure(figs: _Figures, traj: Any) -> None:
    if traj.orientation is None or traj.orientation_target is None:
        return
    t = np.asarray(traj.demo.t)
    k = _keep(len(t))
    demo = np.degrees(np.asarray(traj.orientation_target))
    fitted = np.degrees(np.asarray(traj.orientation(np.asarray(traj.u))))
    band = np.degrees(np.asarray(traj.orientation_tolerance)) if traj.orientation_tolerance is not None else None
    fig, ax = figs.figure(3, 1, (11.0, 6.6), sharex=True)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        p = ax[i, 0]
        p.plot(t[k], demo[k, i], color=DEMO, lw=0.8, label="demonstration")
        if band is not None:
            p.fill_between(t[k], demo[k, i] - band[k], demo[k, i] + band[k], color=TUBE, lw=0, label="± ρ_orientation")
        p.plot(t[k], fitted[k, i], lw=1.2, label="fitted")
        p.set_ylabel(f"{name} [°]")
        p.grid(True, lw=0.4, alpha=0.5)
        if i == 0:
            p.legend(loc="best", fontsize="small")
    ax[-1, 0].set_xlabel("t [s]")
    figs.add(
        "orientation",
        fig,
        "Orientation as fitted (local roll, pitch, yaw about the mean orientation): the demonstration, "
        "its bounds ± ρ_orientation and the fit.",
    )


# ------------------------------------------------------------------ tables


def _num(v: Any, fmt: str = "{:.6g}") -> str:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return "—"
    return fmt.format(v)


def _pct(v: Any) -> str:
    return _num(v * 100 if isinstance(v, int | float) and not isinstance(v, bool) else None, "{:+.2f} %")


def _table(caption: str, head: list[str], rows: list[list[str]], table_id: str) -> str:
    """Cells are already escaped."""
    th = "".join(f'<th scope="col">{h}</th>' for h in head)
    body = "".join(
        "<tr>" + "".join(f'<th scope="row">{c}</th>' if i == 0 else f"<td>{c}</td>" for i, c in enumerate(r)) + "</tr>"
        for r in rows
    )
    return (
        f'<div class="table"><table id="{table_id}"><caption>{caption}</caption><thead><tr>{th}</tr></thead>'
        f"<tbody>{body}</tbody></table></div>"
    )


def _metrics(traj: Any, job: JobRecord | None) -> tuple[Mapping[str, Any], Mapping[str, Any], Mapping[str, Any], str]:
    if job is not None:
        return job.metrics.before, job.metrics.after, job.metrics.change, "the job's record"
    mm = Metrics.measure(traj)
    return mm.before, mm.after, mm.change, "emgpost.results.Metrics (no job record)"


def table_ii(traj: Any, job: JobRecord | None) -> str:
    before, after, change, src = _metrics(traj, job)
    u = _e(traj.units)
    rows = [
        ("peak speed", f"{u}/s", "peak_speed"),
        ("mean speed", f"{u}/s", "mean_speed"),
        ("peak acceleration", f"{u}/s²", "peak_acceleration"),
        ("mean acceleration", f"{u}/s²", "mean_acceleration"),
        ("jerk MAV", f"{u}/s³", "jerk_MAV"),
        ("jerk MHAV", f"{u}/s³", "jerk_MHAV"),
        ("path length", u, "path_length"),
        ("duration", "s", "duration_s"),
    ]
    body = []
    for label, unit, key in rows:
        b, a = before.get(key), after.get(key)
        c = change.get(key)
        if c is None and isinstance(a, int | float) and isinstance(b, int | float) and b:
            c = a / b - 1.0
        body.append([f"{label} [{unit}]", _num(b), _num(a), _pct(c)])
    return _table(
        f"Table II: peak and mean speed and acceleration, jerk, before and after (from {src}; MHAV is “—” when "
        "the jerk has no upper outliers)",
        ["metric", "before (demonstration)", "after (fit)", "change"],
        body,
        "table-ii",
    )


def table_iii(job: JobRecord | None, sensitivity: list[dict[str, Any]] | None) -> str:
    if job is None:
        return "<p>Table III needs the job's record (the costs are in it); this report was written without one.</p>"
    fit, n, b = job.position.fit, job.position.search.N, job.position.fit.baseline
    cols: list[tuple[str, Any, Any, Any, Any, Any]] = [
        (
            "least squares (λ = 0)",
            b.get("least_squares_J1"),
            b.get("least_squares_J2"),
            b.get("least_squares_J"),
            n,
            None,
        ),
        (
            f"smoothing (λ = {_num(fit.lam, '{:.3g}')})",
            b.get("smoothing_J1"),
            b.get("smoothing_J2"),
            b.get("smoothing_J"),
            n,
            None,
        ),
        ("constrained smoothing, ρ = ρ*", fit.J1, fit.J2, fit.J, n, job.position.verification.worst_margin),
    ]
    for s in sensitivity or []:
        name = (
            "fit at ρ*/2"
            if s["rho_scale"] == 0.5
            else "fit at 2ρ*"
            if s["rho_scale"] == 2.0
            else f"fit at {s['rho_scale']:g}ρ*"
        )
        cols.append((name, s.get("J1"), s.get("J2"), s.get("J"), s.get("N"), s.get("worst_margin")))
    head = ["", *(_e(col[0]) for col in cols)]
    mscale, munit = (1e3, "mm") if job.metrics.units == "m" else (1.0, _e(job.metrics.units))
    rows = [
        ["J1 = Σ w‖s(u*) − q‖²"] + [_num(col[1]) for col in cols],
        ["J2 = ∫‖s″(u)‖² du"] + [_num(col[2]) for col in cols],
        ["J = J1 + λ J2"] + [_num(col[3]) for col in cols],
        ["N (control points − 1)"] + [_num(col[4], "{:d}") if isinstance(col[4], int) else "—" for col in cols],
        [f"worst margin [{munit}]"]
        + [_num(col[5] * mscale if isinstance(col[5], int | float) else None, "{:.4g}") for col in cols],
    ]
    notes = [s for s in sensitivity or [] if s.get("error")]
    extra = "".join(f'<p class="note">{_e(s["label"])}: {_e(s["error"])}</p>' for s in notes)
    return (
        _table(
            "Table III: the cost terms J1 and J2 of the least-squares, smoothing and constrained smoothing fits"
            + (
                " and the constrained fit rerun at half and double the tolerance (N searched again)"
                if sensitivity
                else ""
            ),
            head,
            rows,
            "table-iii",
        )
        + extra
    )


def certificates_table(job: JobRecord | None, kind: str) -> str:
    certs = job.certificates if job is not None else {}
    if not certs:
        return ""
    unit = "mm" if kind == "cartesian" else "mrad"
    rows = []
    for name, cert in certs.items():
        rows.append(
            [
                _e(name),
                _num(cert.get("points_kept"), "{:d}") if isinstance(cert.get("points_kept"), int) else "—",
                _num(cert.get("samples_checked"), "{:d}") if isinstance(cert.get("samples_checked"), int) else "—",
                _num(
                    cert["worst_margin"] * 1e3 if isinstance(cert.get("worst_margin"), int | float) else None, "{:.4f}"
                ),
                _e(cert.get("path_model", "—")),
                "yes" if cert.get("passed") else "NO",
                _e(", ".join(str(f) for f in cert.get("files", []))),
            ]
        )
    return _table(
        "Program certificates: each program re-read from its file and checked on every demonstrated sample",
        ["exporter", "points kept", "samples checked", f"worst margin [{unit}]", "path model", "passed", "files"],
        rows,
        "certificates",
    )


def _sensitivity(traj: Any) -> list[dict[str, Any]]:
    job = traj.job
    if job is None or job.refit is None:
        raise UsageError("report: sensitivity=true reruns the job's fit, which needs a job (emgpost run/batch/watch)")
    out = []
    for factor, label in ((0.5, "fit at ρ*/2"), (2.0, "fit at 2ρ*")):
        try:
            out.append({**dataclasses.asdict(job.refit(factor)), "label": label})
        except Exception as exc:
            out.append({"rho_scale": factor, "label": label, "error": f"{type(exc).__name__}: {exc}"})
    return out


# ------------------------------------------------------------------ the page

# The page fits its window: each figure scales down to the text column (its viewBox keeps the aspect), long
# input names break anywhere, and a table wider than the window scrolls inside its own box, not the page. Table
# cells only break a word that cannot fit otherwise ("anywhere" there would size columns to single letters).
CSS = """*{box-sizing:border-box}body{font-family:sans-serif;margin:1.5em auto;padding:0 1.5em;color:#222;max-width:1400px}
h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.4em}h1,caption,figcaption,li,p{overflow-wrap:anywhere}th,td{overflow-wrap:break-word}
figure{margin:1em 0}figcaption{color:#555;font-size:.9em;max-width:900px}.table{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;font-size:.9em;margin:1em 0}caption{text-align:left;font-weight:bold;padding:4px 0}
th,td{border:1px solid #ddd;padding:3px 8px;text-align:right;vertical-align:top}
th[scope=row],thead th{background:#f4f4f4;font-weight:normal;text-align:left}svg.fig{display:block;max-width:100%;height:auto}
.note{color:#a33}"""


def render(traj: Any, options: Mapping[str, Any]) -> str:
    """The report page as HTML text."""
    job: JobRecord | None = traj.job
    sensitivity = _sensitivity(traj) if _flag(options, "sensitivity") else None
    unit = traj.units
    scale, su = (1e3, "mm") if unit == "m" else (1.0, unit)
    sigma = _sigma_used(traj, job)
    figs = _Figures()
    fitted = np.asarray(traj.spline(np.asarray(traj.u)))  # s(u_j) at every demonstrated sample, evaluated once
    _path_figure(figs, traj, sigma, scale, su)
    profiles.position_figure(figs, traj, fitted, scale, su)
    _kinematics_figure(figs, traj, scale, su)
    _stiffness_figure(figs, traj, sigma, scale, su, traj.tolerance.mapper)
    profiles.deviation_figure(figs, traj, fitted)
    how = _margins_figure(figs, traj, fitted, scale, su)
    _orientation_figure(figs, traj)
    from emgpost_report.robotpanel import robot_figure

    robot_figure(figs, traj)
    src = traj.info.get("source", "demonstration")
    if job is not None:
        v = job.position.verification
        head = (
            f"{src}: N = {job.position.search.N}, {job.position.constraints.name}/{job.position.fit.solver}, worst margin "
            f"{v.worst_margin * scale:.4f} {su} ({'verified' if v.passed else 'FAILED'})"
        )
    else:
        head = f"{src}: {traj.kind} trajectory, {traj.duration:.3f} s"
    given = options.get("title")
    if given is not None and (not isinstance(given, str) or len(given) > 200):  # as declared (MAX_TITLE)
        raise UsageError(f"report: title must be text of at most 200 characters, got {str(given)[:60]!r}")
    title = given or head
    body = "\n".join(f"<figure>{svg}<figcaption>{_e(cap)}</figcaption></figure>" for _n, svg, cap in figs.items)
    notes = list(job.notes) if job is not None else []
    tables = [table_ii(traj, job), table_iii(job, sensitivity), certificates_table(job, traj.kind)]
    version = traj.info.get("emgpost_version", "unknown")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta name="viewport" content="width=device-width, initial-scale=1"><title>emgpost report: {_e(src)}</title>'
        f"<style>{CSS}</style></head><body><h1>{_e(title)}</h1>\n"
        f'<section id="figures"><h2>Figures</h2>\n{body}\n</section>\n'
        f'<section id="metrics"><h2>Metrics</h2>\n{"".join(tables)}\n'
        f"<p>Margins: {_e(how)}.</p></section>\n"
        + (
            f'<section id="notes"><h2>Notes</h2><ul>{"".join(f"<li>{_e(n)}</li>" for n in notes)}</ul></section>\n'
            if notes
            else ""
        )
        + f"<p><small>emgpost {_e(version)}; static page: no script, no network.</small></p></body></html>\n"
    )


def write(traj: Any, path: Path, options: Mapping[str, Any]) -> Path:
    """Write report.html atomically."""
    atomic.write_text(path, render(traj, options))
    return path
