"""Value types that flow between the host and its plugins.

All are frozen dataclasses over read-only numpy arrays; shapes and units are
in the field comments. ``eq=False`` because array equality breaks the
generated ``__eq__``. SI inside: metres, radians, seconds.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from emgpost import lazy

if TYPE_CHECKING:  # annotations only: scipy.sparse costs start-up more than numpy, click and pluggy together
    import numpy as np
    import numpy.typing as npt
    import scipy.sparse as sp

    FloatArray = npt.NDArray[np.float64]
    IntArray = npt.NDArray[np.int64]
else:  # numpy on first use: registering the plugins (`emgpost plugins`, `emgpost backends`) imports none of it
    np = lazy.module("numpy")
    # At run time the aliases serve only ``cast`` and generic subscripts (annotations are never evaluated), which
    # take any type: Any, so naming them imports no numpy.
    FloatArray = Any
    IntArray = Any

CONE_KINDS = frozenset({"zero", "nonneg", "soc"})


def freeze(obj: object, *names: str, dtype: type | None = None) -> None:
    """Replace array fields of a frozen dataclass by read-only copies (float64 unless ``dtype`` says otherwise)."""
    if dtype is None:
        dtype = np.float64
    for name in names:
        value = getattr(obj, name)
        if value is None:
            continue
        arr: np.ndarray[Any, Any] = np.array(value, dtype=dtype, copy=True)
        arr.setflags(write=False)
        object.__setattr__(obj, name, arr)


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class EmgStream:
    """Raw surface EMG as recorded, on its own clock and rate.

    Timestamps are per sample (batched messages are unrolled by the reader)
    and on the same time base as the pose they go with; gaps (packet loss)
    show as jumps in ``t``.
    """

    t: FloatArray  # (m,) seconds, strictly increasing
    x: FloatArray  # (m, c) raw sEMG in millivolts (unfiltered; NaN where a sample was lost)
    channels: tuple[str, ...]  # (c,) names, e.g. ("emg0", ..., "emg7")
    source: str = ""  # where it came from: file, topic, columns

    def __post_init__(self) -> None:
        freeze(self, "t", "x")
        if self.t.ndim != 1 or self.x.ndim != 2 or self.x.shape[0] != self.t.shape[0]:
            raise ValueError(f"EMG {self.source}: t must be (m,) and x (m, c); got {self.t.shape} and {self.x.shape}")
        if len(self.channels) != self.x.shape[1]:
            raise ValueError(f"EMG {self.source}: {len(self.channels)} channel names for {self.x.shape[1]} columns")
        if self.t.shape[0] > 1 and not np.all(np.diff(self.t) > 0):
            raise ValueError(f"EMG {self.source}: timestamps must strictly increase")

    @property
    def rate(self) -> float:
        """Mean sample rate in Hz (0 for fewer than two samples)."""
        return float((len(self.t) - 1) / (self.t[-1] - self.t[0])) if len(self.t) > 1 else 0.0


DEMONSTRATION_KINDS = ("cartesian", "joint", "orientation")


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Demonstration:
    """One recorded demonstration on the pose clock.

    A reader fills what its file holds; the host checks the invariants here so
    every reader gets the same, clear errors.
    """

    t: FloatArray  # (n,) seconds, strictly increasing
    q: FloatArray  # (n, d) position in metres (cartesian) or radians (joint, orientation)
    axes: tuple[str, ...]  # (d,) names, e.g. ("x", "y", "z")
    # "orientation": local roll-pitch-yaw [rad] about the mean orientation, the target of the orientation problem that
    # the host builds from a Cartesian demonstration's quaternions (emgpost.problem.FitSpec); readers never return it
    kind: Literal["cartesian", "joint", "orientation"] = "cartesian"
    quat: FloatArray | None = None  # (n, 4) orientation quaternion (x, y, z, w), unit
    sigma: FloatArray | None = None  # (n,) stiffness index in [0, 1], if the file had one
    emg: EmgStream | None = None  # raw sEMG during the demonstration, if recorded
    mvc: EmgStream | None = None  # the MVC calibration recording (three squeezes), if recorded
    source: Path | None = None  # the file or directory it was read from
    meta: dict[str, Any] = field(default_factory=dict)  # reader notes for the manifest

    def __post_init__(self) -> None:
        freeze(self, "t", "q", "quat", "sigma")
        where = f" in {self.source}" if self.source else ""
        if self.kind not in DEMONSTRATION_KINDS:
            raise ValueError(
                f"unknown demonstration kind {self.kind!r}{where}; valid: {', '.join(DEMONSTRATION_KINDS)}"
            )
        if self.t.ndim != 1:
            raise ValueError(f"time must be 1-D{where}, got shape {self.t.shape}")
        if self.q.ndim != 2 or self.q.shape[0] != self.t.shape[0]:
            raise ValueError(f"q must have shape (n, d) with n={self.t.shape[0]}{where}, got {self.q.shape}")
        if len(self.axes) != self.q.shape[1]:
            raise ValueError(f"{len(self.axes)} axis names for {self.q.shape[1]} columns{where}")
        if self.sigma is not None and self.sigma.shape != self.t.shape:
            raise ValueError(f"sigma must have shape {self.t.shape}{where}, got {self.sigma.shape}")
        if self.quat is not None and self.quat.shape != (self.t.shape[0], 4):
            raise ValueError(f"quat must have shape ({self.t.shape[0]}, 4){where}, got {self.quat.shape}")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def dim(self) -> int:
        """Number of axes d."""
        return int(self.q.shape[1])

    @property
    def duration(self) -> float:
        """t_n - t_0 in seconds."""
        return float(self.t[-1] - self.t[0])


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ToleranceProfile:
    """How far the trajectory may deviate from each sample.

    ``rho`` is the scalar radius used by ball and cylinder constraints;
    ``rho_axis`` the per-axis half-widths used by box constraints (defaults to
    ``rho`` on every axis).
    """

    rho: FloatArray  # (n,) in units of Demonstration.q, > 0
    rho_axis: FloatArray | None = None  # (n, d) in units of Demonstration.q, > 0
    mapper: str = ""  # name of the mapper that produced it
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        freeze(self, "rho", "rho_axis")
        if self.rho.ndim != 1:
            raise ValueError(f"rho must be 1-D, got shape {self.rho.shape}")
        if not np.all(np.isfinite(self.rho)) or np.any(self.rho <= 0):
            raise ValueError("rho must be finite and > 0 at every sample")
        if self.rho_axis is not None:
            if self.rho_axis.ndim != 2 or self.rho_axis.shape[0] != self.rho.shape[0]:
                raise ValueError(f"rho_axis must have shape (n, d), got {self.rho_axis.shape}")
            if not np.all(np.isfinite(self.rho_axis)) or np.any(self.rho_axis <= 0):
                raise ValueError("rho_axis must be finite and > 0 at every sample")

    def per_axis(self, d: int) -> FloatArray:
        """Per-axis half-widths, (n, d)."""
        if self.rho_axis is not None:
            return self.rho_axis
        return np.repeat(self.rho[:, None], d, axis=1)


# --------------------------------------------------------------------------- cones


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ConeBlock:
    """Solver-neutral constraint rows in *error space*, one cone per sample.

    For every listed sample j with error e_j = s(u*_j) - q_j (d,),
    ``h[i] - G[i] @ e_j`` must lie in the cone: the non-negative orthant
    (``nonneg``, m rows), the second-order cone {(t, v): ||v|| <= t}
    (``soc``, m = 1 + dim v) or {0} (``zero``). The rows do not depend on the
    number of control points, so one set serves the whole N search, and with
    orthonormal rows of G the slack is a distance in the units of q.
    """

    kind: Literal["zero", "nonneg", "soc"]
    label: str  # what the rows mean, e.g. "ball", "cylinder-radial"
    samples: IntArray  # (k,) sample indices j, interior samples only
    G: FloatArray  # (k, m, d); copied once, unless read-only (e.g. np.broadcast_to of one (m, d) matrix)
    h: FloatArray  # (k, m); likewise
    parent: ConeBlock | None = None  # the second-order cone block this polytope was inscribed in, if any
    inscribed: float = 1.0  # c with {a_iᵀv <= c t} inside {||v|| <= t}, for ``parent``
    # Derived once, for the hot loops (the N search evaluates every sample's slack per N):
    _g0: FloatArray | None = field(init=False, repr=False, compare=False)  # (m, d) when every sample has the same G
    _pairs: bool = field(
        init=False, repr=False, compare=False
    )  # rows m/2.. are minus rows ..m/2 with the same h: |g e| <= h
    _span: tuple[int, int] | None = field(init=False, repr=False, compare=False)  # samples == range(a, b)
    _zero_first: bool = field(init=False, repr=False, compare=False)  # soc whose t row of G is 0 (t = h_0)
    _lazy: dict[str, Any] = field(init=False, repr=False, compare=False)  # transposed copies, made on first use

    def __post_init__(self) -> None:
        if self.kind not in CONE_KINDS:
            raise ValueError(f"unknown cone kind {self.kind!r}; valid: {sorted(CONE_KINDS)}")
        # One read-only copy each, stored sample-minor ((d, m, k) and (m, k)) because the
        # hot loops run over samples; G and h are (k, m, d) and (k, m) views of it.
        for name, axes in (("G", (2, 1, 0)), ("h", (1, 0))):
            value = getattr(self, name)
            if isinstance(value, np.ndarray) and value.dtype == np.float64 and not value.flags.writeable:
                continue  # read-only already (e.g. a broadcast of one row for all samples): kept as given
            store = np.ascontiguousarray(np.transpose(np.asarray(value, dtype=np.float64), axes))
            store.setflags(write=False)
            object.__setattr__(self, name, np.transpose(store, axes))
        freeze(self, "samples", dtype=np.int64)
        k = self.samples.shape[0]
        if self.G.ndim != 3 or self.G.shape[0] != k:
            raise ValueError(f"{self.label}: G must have shape ({k}, m, d), got {self.G.shape}")
        if self.h.shape != self.G.shape[:2]:
            raise ValueError(f"{self.label}: h must have shape {self.G.shape[:2]}, got {self.h.shape}")
        if self.kind == "soc" and self.G.shape[1] < 2:
            raise ValueError(f"{self.label}: a second-order cone needs m >= 2 rows")
        g0 = None
        if k and (self.G.strides[0] == 0 or bool(np.all(self.G[:1] == self.G))):
            g0 = np.array(self.G[0])
            g0.setflags(write=False)
        m = self.G.shape[1]
        pairs = self.kind == "nonneg" and m % 2 == 0 and k > 0
        if pairs:  # on the shared rows where there are some: no per-sample temporaries
            g = self.G if g0 is None else g0[None]
            pairs = bool(np.array_equal(g[:, : m // 2], -g[:, m // 2 :]))
            if pairs and not (self.h.strides[1] == 0 and m > 1):
                pairs = bool(np.array_equal(self.h[:, : m // 2], self.h[:, m // 2 :]))
        span = None
        if k and self.samples[-1] - self.samples[0] == k - 1 and bool(np.all(np.diff(self.samples) == 1)):
            span = (int(self.samples[0]), int(self.samples[-1]) + 1)
        zero_first = self.kind == "soc" and k > 0 and g0 is None and not bool(np.any(self.G[:, 0, :]))
        object.__setattr__(self, "_g0", g0)
        object.__setattr__(self, "_pairs", pairs)
        object.__setattr__(self, "_zero_first", zero_first)
        object.__setattr__(self, "_span", span)
        object.__setattr__(self, "_lazy", {})

    @property
    def shared_G(self) -> FloatArray | None:
        """The (m, d) rows of G when every sample has the same ones (read-only), else None."""
        return self._g0

    @property
    def sample_span(self) -> tuple[int, int] | None:
        """(a, b) when ``samples`` is range(a, b), else None."""
        return self._span

    @property
    def paired(self) -> bool:
        """Non-negative rows m/2.. are minus rows ..m/2 with the same h: the block is |g e| <= h."""
        return self._pairs

    @property
    def zero_t_row(self) -> bool:
        """A second-order cone whose t row of G is 0 (t = h_0 at every sample)."""
        return self._zero_first

    @property
    def rows_per_sample(self) -> int:
        """m, the rows (cone dimension for soc) per sample."""
        return int(self.G.shape[1])

    def _t(self, name: str) -> FloatArray:
        """Sample-minor, row-contiguous layouts: h as (m, k), G as (d, m, k); views where G and h are stored so."""
        if name not in self._lazy:
            arr = self.h.T if name == "h" else np.transpose(self.G, (2, 1, 0))
            self._lazy[name] = arr if arr.flags.c_contiguous else np.ascontiguousarray(arr)
        res: FloatArray = self._lazy[name]
        return res

    def errors_of(self, et: FloatArray) -> FloatArray:
        """The block's samples' errors from errors of all samples in (d, n) layout, (d, k)."""
        if self._span is not None:
            return et[:, self._span[0] : self._span[1]]
        return np.take(et, self.samples, axis=1)  # 4x faster than et[:, samples] on (3, 60 000)

    def _h_cols(self, sel: Any, rows: slice = slice(None)) -> FloatArray:
        """h of the entries ``sel`` as (m, k'): a view for slices, a gather of only those entries otherwise."""
        if self.h.strides[1] == 0 and self.h.shape[1] > 1:  # one value per sample, broadcast over the rows
            return self.h[sel, :1].T
        return self._t("h")[rows, sel] if isinstance(sel, slice) else self.h[sel, rows].T

    def _ge(self, e: FloatArray, sel: Any, rows: slice = slice(None)) -> FloatArray:
        """G e of the entries ``sel`` and ``rows``, (m', k')."""
        if self._g0 is not None:  # multiply-adds: a BLAS call this thin spends more on its threads than it computes
            g0 = self._g0[rows]
            acc: FloatArray = g0[:, :1] * e[0]
            for axis in range(1, g0.shape[1]):
                acc += g0[:, axis : axis + 1] * e[axis]
            return acc
        if isinstance(sel, slice):  # one multiply-add per axis on contiguous rows: faster than einsum for small d
            g = self._t("G")[:, rows, sel]
            out = g[0] * e[0]
            for axis in range(1, g.shape[0]):
                out += g[axis] * e[axis]
            res: FloatArray = out
            return res
        res = np.einsum("kmd,dk->mk", self.G[sel, rows], e)
        return res

    def slack_cols(self, e: FloatArray, sel: Any = slice(None)) -> FloatArray:
        """(m, k') slacks h - G e of the entries ``sel`` (slice or indices), given their errors ``e`` (d, k')."""
        if self._zero_first:  # a cone whose t row of G is zero: t = h_0, no product needed
            h = self._h_cols(sel)
            s = np.empty((h.shape[0], e.shape[1]))
            s[0] = h[0]
            s[1:] = h[1:] - self._ge(e, sel, slice(1, None))
            return s
        return self._h_cols(sel) - self._ge(e, sel)

    def margin_cols(self, e: FloatArray, sel: Any = slice(None)) -> FloatArray:
        """Signed distance inside the cone (>= 0 is feasible) of the entries ``sel``, (k',).

        For an inscribed polytope the sign is exact but, where a sample lies in
        the ball of radius c·t (so inside every facet), the value is the lower
        bound c·t - ||v||: it spares evaluating dozens of facets per sample.
        """
        if self.parent is not None and self.kind == "nonneg":
            ps = self.parent.slack_cols(e, sel)
            out = self.inscribed * ps[0] - np.sqrt(np.einsum("mk,mk->k", ps[1:], ps[1:]))
            unsure = np.flatnonzero(out < 0)
            if len(unsure):
                idx = np.arange(self.samples.shape[0])[sel][unsure]
                out[unsure] = np.min(self.slack_cols(e[:, unsure], idx), axis=0)
            res: FloatArray = out
            return res
        if self.kind == "nonneg" and self._pairs:  # min(h - g e, h + g e) = h - |g e|: half the rows
            half = self.G.shape[1] // 2
            s = np.abs(self._ge(e, sel, slice(0, half)))
            np.subtract(self._h_cols(sel, slice(0, half)), s, out=s)
            res = np.minimum.reduce(s, axis=0) if half > 1 else s[0]
            return res
        s = self.slack_cols(e, sel)
        if self.kind == "nonneg":
            res = np.minimum.reduce(s, axis=0) if len(s) > 1 else s[0].copy()
            return res
        if self.kind == "zero":
            res = -np.maximum.reduce(np.abs(s), axis=0)
            return res
        res = s[0] - np.sqrt(np.einsum("mk,mk->k", s[1:], s[1:]))
        return res

    def take(self, idx: IntArray, samples: IntArray | None = None) -> ConeBlock:
        """The block restricted to entries ``idx`` (its parent too), optionally renumbering their samples."""
        k, m, d = len(idx), self.G.shape[1], self.G.shape[2]
        if self._g0 is not None:
            g = np.broadcast_to(self._g0, (k, m, d))
        else:  # gathered in the sample-minor layout the block stores, so it is not copied again
            gt = np.take(self._t("G"), idx, axis=2)
            gt.setflags(write=False)
            g = np.transpose(gt, (2, 1, 0))
        if self.h.strides[1] == 0 and m > 1:
            h = np.broadcast_to(self.h[idx, :1], (k, m))
        else:
            ht = np.take(self._t("h"), idx, axis=1)
            ht.setflags(write=False)
            h = ht.T
        return ConeBlock(
            kind=self.kind,
            label=self.label,
            samples=self.samples[idx] if samples is None else samples,
            G=g,
            h=h,
            parent=None if self.parent is None else self.parent.take(idx, samples),
            inscribed=self.inscribed,
        )

    def slack(self, errors: FloatArray) -> FloatArray:
        """h - G e for the block's samples, (k, m); ``errors`` is (n, d) over all samples."""
        return self.slack_cols(errors[self.samples].T).T

    def slack_at(self, idx: IntArray, errors: FloatArray) -> FloatArray:
        """``slack`` for the block's entries ``idx`` only, (len(idx), m)."""
        return self.slack_cols(errors[self.samples[idx]].T, idx).T

    def margin(self, errors: FloatArray) -> FloatArray:
        """``margin_cols`` of every entry; ``errors`` is (n, d) over all samples, (k,)."""
        return self.margin_cols(errors[self.samples].T)


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ConstraintRows:
    """What a constraint set emits for one demonstration."""

    blocks: tuple[ConeBlock, ...]
    notes: tuple[str, ...] = ()  # e.g. "412 samples fell back to a ball (hand still)"
    meta: dict[str, Any] = field(default_factory=dict)  # counts for the manifest

    @property
    def cones(self) -> frozenset[str]:
        """The cone kinds used."""
        return frozenset(b.kind for b in self.blocks)


# --------------------------------------------------------------------------- solver


class Status(enum.Enum):
    """Outcome of a solve, mapped from each backend's own statuses."""

    SOLVED = "solved"
    INACCURATE = "solved-inaccurate"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max-iterations"
    NUMERICAL = "numerical-error"
    FAILED = "failed"


@dataclass(frozen=True, slots=True, kw_only=True)
class ConeSpec:
    """``count`` consecutive cones of one kind and dimension, in row order."""

    kind: Literal["zero", "nonneg", "soc"]
    dim: int
    count: int = 1


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class ConicProblem:
    """minimise ½ xᵀPx + cᵀx  subject to  A x + s = b, s in K.

    K is the product of ``cones`` in row order. P is symmetric (full, not a
    triangle); backends take the part they need.
    """

    P: sp.csc_matrix  # (n_x, n_x)
    c: FloatArray  # (n_x,)
    A: sp.csc_matrix  # (m, n_x)
    b: FloatArray  # (m,)
    cones: tuple[ConeSpec, ...]

    def __post_init__(self) -> None:
        freeze(self, "c", "b")
        # Checked here because some native backends crash the process on inconsistent sizes.
        n = self.P.shape[0]
        if self.P.shape != (n, n) or self.c.shape != (n,) or self.A.shape[1] != n:
            raise ValueError(f"inconsistent sizes: P {self.P.shape}, c {self.c.shape}, A {self.A.shape}")
        rows = sum(c.dim * c.count for c in self.cones)
        if rows != self.A.shape[0] or self.b.shape[0] != rows:
            raise ValueError(f"cones cover {rows} rows, A has {self.A.shape[0]}, b has {self.b.shape[0]}")

    @property
    def n_var(self) -> int:
        """Number of unknowns."""
        return int(self.P.shape[0])

    @property
    def cone_kinds(self) -> frozenset[str]:
        """Cone kinds present."""
        return frozenset(c.kind for c in self.cones if c.count and c.dim)


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class Solution:
    """What a backend returns."""

    x: FloatArray | None  # (n_x,) primal solution, None when there is none
    status: Status
    backend: str
    status_text: str  # the backend's own status name
    iterations: int
    solve_time: float  # seconds, wall clock inside the backend
    warm_started: bool = False

    def __post_init__(self) -> None:
        freeze(self, "x")


# --------------------------------------------------------------------------- capabilities


@dataclass(frozen=True, slots=True, kw_only=True)
class SolverCapabilities:
    """What a solver backend can take, as data the host and tests read."""

    cones: frozenset[str]  # subset of CONE_KINDS it accepts natively
    warm_start: bool = False  # uses an initial primal guess
    accuracy: float = 1e-7  # feasibility it promises on the scaled problem (dimensionless)
    preference: int = 100  # default-choice rank among backends that fit (lower first); from bench/bench.py
    note: str = ""  # what to know before choosing it, e.g. where it is slow, with the figure (`emgpost backends`)

    @property
    def second_order_cones(self) -> bool:
        """Whether it takes second-order cones natively."""
        return "soc" in self.cones


@dataclass(frozen=True, slots=True, kw_only=True)
class ConstraintCapabilities:
    """What a constraint set emits and which dimensions it supports."""

    emits: frozenset[str]  # cone kinds in its blocks
    dims: tuple[int, ...] | None = None  # supported d; None = any


@dataclass(frozen=True, slots=True, kw_only=True)
class ReaderCapabilities:
    """Which inputs a reader takes."""

    suffixes: tuple[str, ...]  # e.g. (".csv",)
    directories: bool = False  # reads a directory (rosbag2)
    description: str = ""
    # The units it reports while reading (emgpost.events.report), e.g. ("bytes",): read of the input's size.
    reports: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class MapperCapabilities:
    """A stiffness-to-tolerance mapper's properties."""

    monotone: bool = True  # non-increasing in sigma (required)
    description: str = ""


@dataclass(frozen=True, slots=True)
class ExportOption:
    """One option an exporter takes (``export_options.NAME.KEY``): its key, the values it accepts and what it does.

    ``schema`` is a JSON-Schema fragment (draft 2020-12) of every value the exporter takes for it, bounded: a number
    has a finite minimum and maximum, an integer too, a string a ``maxLength`` (and an ``enum`` or ``pattern``), an
    array a fixed or bounded length of such items; ``anyOf`` joins alternatives (``"tolerance"``, ``"none"`` or a
    number). Every given value is checked against it before the input is read (exit 2, naming the exporter, the
    option and what it accepts), so the exporter's own checks at export time see only such values. Rules the schema
    cannot state (a quaternion of norm 1, a reserved word of the language, two options that go together) stay in the
    exporter. ``emgpost.options`` has builders (``number``, ``integer``, ``text``, ``choice``, ...).
    """

    key: str
    schema: Mapping[str, Any] = field(hash=False)  # a dict: left out of the hash, so the capabilities stay hashable
    help: str = ""


def option_key(option: str | ExportOption) -> str:
    """The key of a declared exporter option, given as a plain key or as an ``ExportOption``."""
    return option if isinstance(option, str) else option.key


@dataclass(frozen=True, slots=True, kw_only=True)
class ExporterCapabilities:
    """What an exporter writes."""

    outputs: tuple[str, ...]  # file names or patterns it writes, e.g. ("trajectory.json",)
    kinds: tuple[str, ...] = ("cartesian", "joint")  # demonstration kinds it accepts
    description: str = ""
    # Writes a program the controller interpolates itself (points, blends): the job then keeps a share of
    # each tolerance for that path (JobOptions.program_share) and the exporter certifies its file.
    controller_path: bool = False
    # Reads what the job knows (``Trajectory.job``: the manifest with the program certificates, the verification's
    # per-sample margins, a refit at a scaled tolerance): such an exporter runs after every other one (the report).
    reads_job: bool = False
    # The options it takes (export_options.NAME.KEY): others are refused before the read, with "did you mean". An
    # ExportOption also bounds the values (checked before the read); a plain key is checked for its name only.
    # None: not declared, so not checked (exporters written before this field keep working).
    options: tuple[str | ExportOption, ...] | None = None
    # The axes a Cartesian demonstration must have (e.g. ("x", "y", "z") for a robot program); None: any. A demo
    # of another kind (``kinds``) or with other axes is refused after the read, before the fit.
    axes: tuple[str, ...] | None = None
    # The units it reports while writing (emgpost.events.report), e.g. ("rows",): written of all of them.
    reports: tuple[str, ...] = ()

    def option_keys(self) -> tuple[str, ...] | None:
        """The declared option keys (None: not declared)."""
        return None if self.options is None else tuple(option_key(o) for o in self.options)
