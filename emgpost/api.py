"""The Python API: ``emgpost.fit`` (arrays in, a :class:`Fit` in memory) and ``emgpost.run`` (the CLI's job).

Both take the job's options by their job-file keys (``rho_min=0.002``,
``time_law="time-optimal"``, ``export_options={"krl": {...}}``) and check
them as a job file is checked, so a misspelt key gets the same one-line
error, with "did you mean", as ``emgpost config check`` gives. Every error
is an :class:`emgpost.errors.EmgpostError` subclass carrying that line.

This module is the top of the house, beside ``emgpost.app``: the package
root loads it on first use of ``emgpost.fit``, ``emgpost.run`` or
``emgpost.Fit`` (PEP 562), so ``from emgpost import hookimpl`` in a plugin
never loads the job machinery.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emgpost.errors import UsageError
from emgpost.job import Job, JobOptions
from emgpost.jobs import config, manifest, outputs, pipeline
from emgpost.jobs import plugins as host_plugins
from emgpost.jobs.options import check_job
from emgpost.sigma import reader_meta, sigma_on_pose_clock
from emgpost.trajectory import JobResult
from emgpost.types import Demonstration, FloatArray

if TYPE_CHECKING:
    from scipy.interpolate import BSpline as ScipyBSpline

__all__ = ["Fit", "fit", "run"]

log = logging.getLogger("emgpost")
CALLER = Path("emgpost.fit()")  # how messages name arrays that came from Python: there is no file


@functools.cache
def _host() -> host_plugins.Host:
    """The plugin host, as the CLI loads it (once per process: entry points are read once)."""
    return host_plugins.load()


def _plain(value: Any) -> Any:
    """A Python value as a job file holds it: lists for tuples and arrays, floats for numpy scalars."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def options_of(given: Mapping[str, Any], source: str) -> JobOptions:
    """JobOptions from job-file keys, checked as a job file is: unknown keys, bounds and plugin names."""
    doc = {k: _plain(v) for k, v in given.items() if v is not None}
    if isinstance(doc.get("exporters"), str):
        doc["exporters"] = [doc["exporters"]]
    return config.from_mapping(doc, host=_host(), source=source).options


def _demonstration(t: Any, positions: Any, sigma: Any, quaternions: Any, name: str) -> tuple[Demonstration, str]:
    """The arrays as a Demonstration on the pose clock, and a hash of them (the manifest's input sha256)."""
    tt = np.ascontiguousarray(t, dtype=np.float64)
    q = np.ascontiguousarray(positions, dtype=np.float64)
    if q.ndim == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[1] not in (2, 3):
        raise UsageError(
            f"{name}: positions must be an (n, 3) or (n, 2) array of x, y[, z] in metres, got shape {q.shape}"
        )
    if tt.ndim != 1 or tt.shape[0] != q.shape[0]:
        raise UsageError(f"{name}: t must be a 1-D array of one time [s] per row of positions, got {tt.shape}")
    for what, arr in (("t", tt), ("positions", q)):
        bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
        if bad.any():
            raise UsageError(f"{name}: {what} is not finite at sample {int(np.argmax(bad))}; remove or fill it first")
    back = np.flatnonzero(np.diff(tt) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise UsageError(
            f"{name}: t must be strictly increasing; t[{k}] = {tt[k]:.9g} s follows t[{k - 1}] = {tt[k - 1]:.9g} s"
        )
    quat = None if quaternions is None else np.ascontiguousarray(quaternions, dtype=np.float64)
    meta: dict[str, Any] = {"reader": "python", "units": {"t": "s", "position": "m"}}
    sig = None
    if sigma is not None:
        on = sigma_on_pose_clock(tt, np.asarray(sigma, dtype=np.float64), None, what="sigma array")
        sig, meta["sigma"] = on.sigma, reader_meta(on, "sigma array")
    h = hashlib.sha256()
    for part in (tt, q, quat, sig):
        h.update(b"-" if part is None else part.tobytes())
    try:
        demo = Demonstration(
            t=tt, q=q, axes=("x", "y", "z")[: q.shape[1]], kind="cartesian", quat=quat, sigma=sig, meta=meta
        )
    except ValueError as exc:
        raise UsageError(f"{name}: {exc}") from None
    return demo, h.hexdigest()


def fit(
    t: Any,
    positions: Any,
    sigma: Any = None,
    *,
    rho_min: float | None = None,
    rho_max: float | None = None,
    constraints: str | None = None,
    solver: str | None = None,
    quaternions: Any = None,
    progress: Callable[[str], None] | None = None,
    **options: Any,
) -> Fit:
    """Fit one demonstration in memory: the CLI's job without its files.

    ``t`` [s] (n,), ``positions`` [m] (n, 3) or (n, 2), ``sigma`` the stiffness
    index in [0, 1] per sample (None: unknown, so ρ_min everywhere),
    ``quaternions`` (n, 4) as x, y, z, w. ``constraints`` defaults to the CLI's
    (cylinder for 3-D, box otherwise); ``options`` are any other job-file keys.
    Nothing is written until :meth:`Fit.export` or :meth:`Fit.report`.
    """
    given = {"rho_min": rho_min, "rho_max": rho_max, "constraints": constraints, "solver": solver, **options}
    given.setdefault("report", False)
    opts = options_of(given, str(CALLER))
    demo, sha = _demonstration(t, positions, sigma, quaternions, str(CALLER))
    return Fit._compute(demo, sha, opts, progress)


def run(input: str | Path, out: str | Path, *, force: bool = False, **options: Any) -> JobResult:
    """The CLI's ``emgpost run INPUT --out OUT``: read, fit, verify and write every output; the JobResult."""
    opts = options_of(options, "emgpost.run()")
    job = Job(input=Path(input), out=Path(out), options=opts, force=force)
    return pipeline.run(job, _host(), progress=lambda m: log.info("%s", m))


@dataclasses.dataclass(frozen=True, eq=False)
class Fit:
    """A fitted, verified demonstration in memory (see :func:`fit`)."""

    computed: pipeline.Computed = dataclasses.field(repr=False)
    demo: Demonstration = dataclasses.field(repr=False)
    progress: Callable[[str], None] | None = dataclasses.field(default=None, repr=False)

    @classmethod
    def _compute(cls, demo: Demonstration, sha: str, opts: JobOptions, progress: Callable[[str], None] | None) -> Fit:
        say = progress or (lambda m: log.info("%s", m))
        job = Job(input=CALLER, out=Path("."), options=opts)
        host = _host()
        check_job(job, host)
        computed = pipeline.compute(job, host, say, input_sha=lambda: sha, env=manifest.environment, demo=demo)
        return cls(computed=computed, demo=demo, progress=progress)

    # ------------------------------------------------------------ what the fit is

    @property
    def options(self) -> JobOptions:
        """The job options the fit ran with."""
        return self.computed.job.options

    @property
    def n(self) -> int:
        """N: the spline has N + 1 control points (the position problem's)."""
        return int(self.computed.fits.pos.result.search.N)

    @property
    def J(self) -> tuple[float, float]:  # the paper's name for the two costs
        """(J1, J2): the weighted squared error and the curvature cost of the position fit."""
        f = self.computed.fits.pos.result.fit
        return float(f.J1), float(f.J2)

    @property
    def verified(self) -> bool:
        """Whether the independent check passed at every sample, for every problem (position, orientation)."""
        f = self.computed.fits
        return bool(f.pos.result.verification.passed and (f.ori is None or f.ori.result.verification.passed))

    @property
    def worst_margin(self) -> float:
        """The smallest margin of the position fit to its tolerance [m]; >= 0 is inside."""
        return float(self.computed.fits.pos.result.verification.worst_margin)

    @property
    def margins(self) -> FloatArray:
        """The position fit's margin at every demonstrated sample [m]: the tightest constraint block's there, and at
        the two interpolated ends their tolerance minus their error."""
        f = self.computed.fits
        out = np.full(self.demo.n, np.inf)
        for _label, idx, margin in f.pos.result.verification.margins:
            np.minimum.at(out, np.asarray(idx, dtype=np.intp), np.asarray(margin, dtype=np.float64))
        free = ~np.isfinite(out)  # the two interpolated ends carry no constraint block: their tolerance minus the error
        err = np.linalg.norm(f.pos.spline(f.problem.u[free]) - self.demo.q[free], axis=1)
        out[free] = f.tolerance.rho[free] - err
        return out

    @property
    def trajectory(self) -> Any:
        """The :class:`emgpost.trajectory.Trajectory` handed to the exporters."""
        return self.computed.trajectory

    @property
    def spline(self) -> ScipyBSpline:
        """The fitted position as a ``scipy.interpolate.BSpline`` over the demonstration's time [s] → [m]."""
        from scipy.interpolate import BSpline as ScipyBSpline

        s, t = self.computed.fits.pos.spline, self.demo.t
        t0, span = float(t[0]), float(t[-1] - t[0])
        return ScipyBSpline(t0 + np.asarray(s.knots) * span, np.asarray(s.coef), s.degree, extrapolate=False)

    def samples(self, rate: float | None = None) -> Any:
        """t, position, velocity, acceleration and ρ at ``rate`` Hz (default: the demonstration's own times),
        as samples.csv holds them: a pandas DataFrame when pandas is installed, else a numpy structured array."""
        traj = self.computed.trajectory
        t = traj.times(rate)
        axes = list(traj.axes)
        cols: dict[str, FloatArray] = {"t": t}
        for prefix, values in (("", traj.position(t)), ("v", traj.velocity(t)), ("a", traj.acceleration(t))):
            cols.update({prefix + a: values[:, i] for i, a in enumerate(axes)})
        cols["rho"] = traj.tolerance_at(t)
        try:
            import pandas as pd  # type: ignore[import-untyped]
        except ImportError:
            arr = np.empty(t.size, dtype=[(k, np.float64) for k in cols])
            for k, v in cols.items():
                arr[k] = v
            return arr
        return pd.DataFrame(cols)

    # ------------------------------------------------------------ writing it

    def export(self, name: str, path: str | Path, /, *, force: bool = False, **exporter_options: Any) -> JobResult:
        """Write exporter ``name``'s outputs and the manifest into the folder ``path``, all or nothing, as
        ``emgpost run -e NAME`` does. A program exporter (krl, rapid, urscript) needs a share of the tolerance for
        its controller path: when the fit was made without one, it is fitted again with it first."""
        doc = {**config.to_mapping(config.JobConfig(options=self.options)), "exporters": [name]}
        doc["export_options"] = {**doc.get("export_options", {}), name: _plain(exporter_options)}
        doc["report"] = name == "report"
        opts = options_of(doc, f"Fit.export({name!r})")
        host = _host()
        job = Job(input=CALLER, out=Path(path), options=opts, force=force)
        check_job(job, host)
        outputs.check_out(job)
        say = self.progress or (lambda m: log.info("%s", m))
        share = pipeline.program_share(opts, host)
        if share != self.computed.fits.problem.share:
            say(f"{name}: fitting again with {share:g} of the tolerance for its path")
            computed = pipeline.compute(
                job, host, say, input_sha=lambda: self.computed.input.sha256, env=manifest.environment, demo=self.demo
            )
        else:
            computed = pipeline.restate(self.computed, job)
        return pipeline.write(computed, host, say)

    def report(self, path: str | Path, /, *, force: bool = False, **options: Any) -> JobResult:
        """report.html (and the manifest) in the folder ``path``: :meth:`export` of the report exporter."""
        return self.export("report", path, force=force, **options)

    def __repr__(self) -> str:
        j1, j2 = self.J
        d = self.demo
        return (
            f"<emgpost.Fit N={self.n} J1={j1:.4g} J2={j2:.4g} worst_margin={self.worst_margin * 1e3:.4g} mm "
            f"verified={self.verified}: {d.n} samples over {d.duration:.3g} s, {', '.join(d.axes)}>"
        )
