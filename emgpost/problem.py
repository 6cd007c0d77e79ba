"""From error-space cone rows to a solver's conic problem.

Constraint sets describe the feasible set of each sample's error e_j in a
form that does not depend on N (``ConeBlock``). This module

- shrinks the rows by a safety distance so a solver's own tolerance cannot
  put the verified result outside the true set,
- replaces second-order cones by inscribed polytopes for QP-only backends
  (a feasible QP point is then feasible for the true cone),
- composes the rows with the B-spline design matrix into ``A x + s = b``,
- decides, once for the host, the fit and the CLI, how a constraint set's
  cones reach a solver (``plan_cones``),
- names each fitting problem of a job (``FitSpec``: position, joints,
  orientation),
- gives a solver backend what every backend shares: its settings applied
  (``apply_settings``), the native call timed with a failure naming it
  (``run_native``) and its status mapped into a ``Solution`` (``native_solution``).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, TypeVar

from emgpost import lazy
from emgpost.errors import CapabilityError, SolverError, UsageError, did_you_mean
from emgpost.types import (
    ConeBlock,
    ConeSpec,
    ConicProblem,
    Demonstration,
    FloatArray,
    IntArray,
    Solution,
    Status,
)

if TYPE_CHECKING:
    import numpy as np
    import scipy.sparse as sp
else:  # imported when a problem is built, not when the solver plugins register
    np = lazy.module("numpy")
    sp = lazy.module("scipy.sparse")

DEFAULT_FACETS = {2: 16, 3: 48}


# --------------------------------------------------------------------------- which problem, which cones


@dataclass(frozen=True, eq=False, slots=True, kw_only=True)
class FitSpec:
    """One fitting problem of a job: a target path, the tolerance its mapper spans, and the rows that hold it.

    A job has one for the demonstration's own axes (``position`` for a Cartesian demonstration, ``joints`` for
    a joint one) and, when the input has quaternions, one for the ``orientation`` as local roll-pitch-yaw
    about the mean orientation (``emgpost.orientation.local_rpy``). ``demo`` is what the mapper's clock and
    the constraint set see: the sample times, the target ``q`` (n, d) and its axis names; for the
    orientation its ``kind`` is ``"orientation"``: angles in radians with no Cartesian geometry, so a
    constraint set that needs a 3-D position (the cylinder) refuses it.
    """

    problem: Literal["position", "joints", "orientation"]
    demo: Demonstration
    rho_min: float  # tolerance at σ = 1, units of demo.q (m, rad)
    rho_max: float  # tolerance at σ = 0
    constraints: str  # the constraint set's name
    constraint_options: Mapping[str, Any] = field(default_factory=dict)
    axis_scale: tuple[float, ...] | None = None  # per-axis factors on ρ (box), position and joints only
    safety: float = 0.0  # the rows handed to the solver are shrunk by this (units of q)
    # Joints: the unit of each axis ("rad" revolute, "m" prismatic; empty: every axis in ``units``). Prismatic axes
    # among revolute ones are held per axis (box) to their own tolerance, ``prismatic_rho`` = (ρ_min, ρ_max) [m].
    axis_units: tuple[str, ...] = ()
    prismatic_rho: tuple[float, float] | None = None

    @property
    def main(self) -> bool:
        """The demonstration's own axes (position or joints), whose stages and manifest keys carry no prefix."""
        return self.problem != "orientation"

    def stage(self, step: str) -> str:
        """The timing key of ``step`` (``"search"`` for the main problem, ``"orientation_search"`` …)."""
        return step if self.main else f"{self.problem}_{step}"

    @property
    def units(self) -> str:
        """Units of q: ``"m"`` for positions, ``"rad"`` for joints (``"m"`` when every joint is prismatic) and orientation."""
        if self.axis_units and all(u == "m" for u in self.axis_units):
            return "m"
        return "m" if self.problem == "position" else "rad"

    @property
    def prismatic(self) -> tuple[int, ...]:
        """The axes in metres among axes in radians (joint demonstrations with prismatic joints), else none."""
        if self.units == "m":
            return ()
        return tuple(k for k, u in enumerate(self.axis_units) if u == "m")

    @property
    def margin_unit(self) -> str:
        """How margins are shown (x 1e3): mm or mrad."""
        return "mm" if self.units == "m" else "mrad"


CONE_HANDLING = {
    "native": "native second-order cones",
    "none": "no second-order cones",
    "cuts": "tangent-plane cuts (exact cones: added where the solution leaves a cone, until none does)",
    "inscribed": "inscribed polytope (conservative: N and J above the exact cones')",
}


@dataclass(frozen=True, slots=True, kw_only=True)
class ConePlan:
    """How the cones of a constraint set reach one solver.

    ``native``: the solver takes every cone; ``none``: there are no second-order cones; ``cuts``: a QP-only
    solver gets each second-order cone as tangent planes, added where the solution leaves it (exact, see
    ``emgpost.engine.solve``); ``inscribed``: each second-order cone is replaced by an inscribed polytope
    (``inscribe``: conservative, N and J above the exact cones').
    """

    handling: Literal["native", "none", "cuts", "inscribed"]
    facets: int | None = None  # polytope facets for ``inscribed`` (None: DEFAULT_FACETS)

    @property
    def exact(self) -> bool:
        """Whether the solver is held to the exact cones."""
        return self.handling != "inscribed"

    @property
    def cuts(self) -> bool:
        """Whether the solve adds tangent-plane cuts for second-order cones."""
        return self.handling == "cuts"

    @property
    def description(self) -> str:
        """One line for people (the manifest's ``solver.cone_handling``)."""
        return CONE_HANDLING[self.handling]

    def apply(self, blocks: tuple[ConeBlock, ...]) -> tuple[tuple[ConeBlock, ...], list[str]]:
        """The rows the solver (and the N search) get, and a note per cone approximated."""
        return inscribe(blocks, self.facets) if self.handling == "inscribed" else (blocks, [])


def plan_cones(
    emits: frozenset[str],
    takes: frozenset[str],
    *,
    cones: str = "exact",
    facets: int | None = None,
    exact: bool = False,
    solver: str = "the solver",
    source: str = "the constraint set",
) -> ConePlan:
    """The one decision of how cones ``emits`` reach a solver that takes ``takes`` natively.

    ``cones`` is the job's ``--cones`` (``"exact"``: cuts on a QP-only solver; ``"inscribed"``: polytopes),
    ``exact`` its ``--exact`` (polytopes refused). Raises ``CapabilityError`` when the solver lacks a cone
    kind other than second-order cones, or when ``exact`` meets ``inscribed``.
    """
    missing = emits - takes
    if missing - {"soc"}:
        raise CapabilityError(
            f"solver {solver!r} cannot take {sorted(missing)} cones emitted by {source!r}; choose another --solver"
        )
    if "soc" not in emits:
        return ConePlan(handling="none")
    if "soc" in takes:
        return ConePlan(handling="native")
    if cones == "inscribed":
        if exact:
            raise CapabilityError(
                "--exact refuses the inscribed-polytope approximation that --cones inscribed asks for; drop one of them"
            )
        return ConePlan(handling="inscribed", facets=facets)
    return ConePlan(handling="cuts")


def shrink(blocks: tuple[ConeBlock, ...], distance: float) -> tuple[ConeBlock, ...]:
    """Tighten every block by ``distance`` (units of q) inward."""
    if distance <= 0:
        return blocks
    out = []
    for blk in blocks:
        h = np.array(blk.h)
        g = blk.G if blk.shared_G is None else blk.shared_G[None]  # shared rows: one norm, not one per sample
        if blk.kind == "nonneg":
            h -= distance * np.linalg.norm(g, axis=2)
        elif blk.kind == "soc":
            # ||v|| <= t with v = h_v - G_v e: a smaller t by distance * ||G_v|| keeps a
            # ball of that radius (in e) around every point inside.
            gv = np.linalg.norm(g[:, 1:, :], axis=(1, 2)) / math.sqrt(max(1, g.shape[1] - 1))
            h[:, 0] -= distance * np.maximum(gv, 1.0)
        out.append(ConeBlock(kind=blk.kind, label=blk.label, samples=blk.samples, G=blk.G, h=h))
    return tuple(out)


@functools.cache
def inscribed_normals(dim: int, facets: int) -> tuple[FloatArray, float]:
    """Unit normals a_i and the factor c with {v: a_iᵀv <= c} inside the unit ball.

    2-D: the regular polygon, c = cos(π/K). 3-D: normals on a Fibonacci sphere;
    the polytope {a_iᵀ v <= 1} is the polar of conv{a_i}, so its farthest vertex
    is 1/min(facet offset of conv{a_i}) and c is that minimum offset. Higher
    dimensions: the inscribed cube (c = 1/√dim).
    """
    if dim == 1:
        return np.array([[1.0], [-1.0]]), 1.0
    if dim == 2:
        k = max(3, facets)
        ang = 2 * np.pi * np.arange(k) / k
        return np.column_stack([np.cos(ang), np.sin(ang)]), math.cos(math.pi / k)
    if dim == 3:
        k = max(8, facets)
        i = np.arange(k) + 0.5
        z = 1 - 2 * i / k
        r = np.sqrt(1 - z * z)
        phi = np.pi * (1 + 5**0.5) * i
        a = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
        from scipy.spatial import (
            ConvexHull,  # only for a 3-D inscribed polytope (QP-only solvers), not at start-up
        )

        hull = ConvexHull(a)
        offsets = -hull.equations[:, -1]
        return a, float(offsets.min())
    eye = np.eye(dim)
    return np.vstack([eye, -eye]), 1.0 / math.sqrt(dim)


def inscribe(blocks: tuple[ConeBlock, ...], facets: int | None = None) -> tuple[tuple[ConeBlock, ...], list[str]]:
    """Replace each second-order cone by an inscribed polytope of non-negative rows."""
    out: list[ConeBlock] = []
    notes: list[str] = []
    for blk in blocks:
        if blk.kind != "soc":
            out.append(blk)
            continue
        dim = blk.rows_per_sample - 1
        k = facets if facets is not None else DEFAULT_FACETS.get(dim, 2 * dim)
        a, c = inscribed_normals(dim, k)
        k, f = blk.samples.shape[0], a.shape[0]
        # A ball's rows are the same for every sample and its centre offset is 0: keep
        # the polytope as broadcast views (48 facets x 600 000 samples would be 0.9 GB).
        if blk.shared_G is not None:
            g = np.broadcast_to(c * blk.shared_G[:1] - a @ blk.shared_G[1:], (k, f, blk.G.shape[2]))
        else:  # built sample-minor, the layout ConeBlock stores, so it is not copied again
            gt = np.transpose(blk.G, (2, 1, 0))  # (d, m, k)
            gt_poly = np.einsum("fi,dik->dfk", -a, gt[:, 1:, :])
            if np.any(blk.G[:, 0, :]):
                gt_poly += c * gt[:, :1, :]
            gt_poly.setflags(write=False)
            g = np.transpose(gt_poly, (2, 1, 0))
        if not np.any(blk.h[:, 1:]):
            h = np.broadcast_to(c * blk.h[:, :1], (k, f))
        else:
            h = c * blk.h[:, :1] - np.einsum("fi,ki->kf", a, blk.h[:, 1:])
        out.append(ConeBlock(kind="nonneg", label=blk.label, samples=blk.samples, G=g, h=h, parent=blk, inscribed=c))
        notes.append(
            f"{blk.label}: {dim}-D second-order cone replaced by an inscribed polytope with "
            f"{a.shape[0]} facets (inscribed radius {c:.4f} of the tolerance)"
        )
    return tuple(out), notes


def worst_margin(blocks: tuple[ConeBlock, ...], errors: FloatArray) -> float:
    """Smallest cone margin over all blocks (>= 0 means every row is satisfied); ``errors`` (n, d)."""
    return MarginCheck(blocks)(errors.T)


def _same_columns(cols: list[Any]) -> list[int]:
    """A group id per entry: entries selecting the same columns (equal slices or equal index arrays) share one."""
    groups: list[int] = []
    for i, c in enumerate(cols):
        for j in range(i):
            d = cols[j]
            same = (
                c == d
                if isinstance(c, slice) and isinstance(d, slice)
                else (
                    not isinstance(c, slice)
                    and not isinstance(d, slice)
                    and c.shape == d.shape
                    and bool(np.array_equal(c, d))
                )
            )
            if same:
                groups.append(groups[j])
                break
        else:
            groups.append(i)
    return groups


def gather_errors(blocks: tuple[ConeBlock, ...], et: FloatArray, groups: list[int]) -> list[FloatArray]:
    """Each block's errors (d, k) from errors of all samples (d, n), one gather per group of ``sample_groups``."""
    done: dict[int, FloatArray] = {}
    out = []
    for blk, g in zip(blocks, groups, strict=True):
        if g not in done:
            done[g] = blk.errors_of(et)
        out.append(done[g])
    return out


def sample_groups(blocks: tuple[ConeBlock, ...]) -> list[int]:
    """``gather_errors``'s grouping of ``blocks``, worked out once."""
    return _same_columns([slice(*b.sample_span) if b.sample_span is not None else b.samples for b in blocks])


class MarginCheck:
    """The worst margin of ``blocks`` on every ``step``-th sample (0, step, 2·step, ...).

    Called with the errors of those samples in (d, ceil(n/step)) layout, the
    layout the N search computes them in. The selection of each block's
    entries is worked out once, so one call per N is only arithmetic.
    """

    def __init__(self, blocks: tuple[ConeBlock, ...], step: int = 1) -> None:
        self.step = step
        self._parts: list[tuple[ConeBlock, Any, Any]] = []  # (block, entries, columns of the errors)
        for blk in blocks:
            k = blk.samples.shape[0]
            if not k:
                continue
            if blk.sample_span is not None:  # entries and columns are strided slices: views, no copies
                a = blk.sample_span[0]
                first = (-a) % step
                count = len(range(first, k, step))
                if count:
                    c0 = (a + first) // step
                    self._parts.append((blk, slice(first, None, step), slice(c0, c0 + count)))
            elif step == 1:
                self._parts.append((blk, slice(None), blk.samples))
            else:  # scattered samples: copy the selected entries once
                sel = np.flatnonzero(blk.samples % step == 0)
                if len(sel):
                    self._parts.append((blk.take(sel), slice(None), blk.samples[sel] // step))

        self._group = _same_columns([cols for _, _, cols in self._parts])

    def __call__(self, et: FloatArray) -> float:
        worst = math.inf
        gathered: dict[int, FloatArray] = {}
        for (blk, sel, cols), g in zip(self._parts, self._group, strict=True):
            if g not in gathered:  # blocks on the same samples (a cylinder's slab and disc) share one gather
                gathered[g] = et[:, cols] if isinstance(cols, slice) else np.take(et, cols, axis=1)
            e = gathered[g]
            if blk.parent is not None:
                # A sample outside the ball is outside its inscribed polytope: one such
                # sample decides infeasibility without evaluating every facet.
                ps = blk.parent.slack_cols(e, sel)
                outer = ps[0] - np.sqrt(np.einsum("mk,mk->k", ps[1:], ps[1:]))
                i = int(np.argmin(outer))
                if outer[i] < 0:
                    entry = np.arange(blk.samples.shape[0])[sel][i : i + 1]
                    worst = min(worst, float(blk.slack_cols(e[:, i : i + 1], entry).min()))
                    continue
            worst = min(worst, float(blk.margin_cols(e, sel).min()))
        return worst


@dataclass(frozen=True, eq=False, slots=True)
class BasisRows:
    """Non-zero basis values of the interior control points at each sample."""

    first: IntArray  # (n,) index of the first non-zero *interior* column (may be -1)
    vals: FloatArray  # (n, p+1) basis values
    n_int: int  # number of interior control points, N - 1


def assemble(
    blocks: tuple[ConeBlock, ...], basis: BasisRows, e0: FloatArray, scale: float
) -> tuple[sp.csc_matrix, FloatArray, tuple[ConeSpec, ...]]:
    """Rows ``A z + s = b`` for z the scaled deviation of the interior control points.

    With e_j = e0_j + scale * B_j Z (Z = z reshaped (N-1, d)), the block rows
    ``h - G e_j in K`` become, after dividing by ``scale`` (cones are
    invariant under positive scaling), ``(G ⊗ B_j) z + s = (h - G e0_j)/scale``.
    """
    d = e0.shape[1]
    p1 = basis.vals.shape[1]
    rows_i, cols_i, vals_i, rhs, cones = [], [], [], [], []
    offset = 0
    for blk in blocks:
        k, m = blk.G.shape[0], blk.G.shape[1]
        if k == 0:
            continue
        first = basis.first[blk.samples]
        bv = basis.vals[blk.samples]
        col = first[:, None] + np.arange(p1)[None, :]  # (k, p+1)
        valid = (col >= 0) & (col < basis.n_int)
        r = offset + np.arange(k)[:, None] * m + np.arange(m)[None, :]  # (k, m)
        shape = (k, m, p1, d)
        rr = np.broadcast_to(r[:, :, None, None], shape)
        cc = np.broadcast_to((col[:, None, :, None] * d + np.arange(d)[None, None, None, :]), shape)
        vv = blk.G[:, :, None, :] * bv[:, None, :, None]
        mask = np.broadcast_to(valid[:, None, :, None], shape)
        rows_i.append(rr[mask])
        cols_i.append(cc[mask])
        vals_i.append(vv[mask])
        rhs.append(((blk.h - np.einsum("kmd,kd->km", blk.G, e0[blk.samples])) / scale).ravel())
        if blk.kind == "soc":
            cones.append(ConeSpec(kind="soc", dim=m, count=k))
        else:
            cones.append(ConeSpec(kind=blk.kind, dim=k * m))
        offset += k * m
    n_x = basis.n_int * d
    if not rows_i:
        return sp.csc_matrix((0, n_x)), np.zeros(0), ()
    a = sp.csc_matrix((np.concatenate(vals_i), (np.concatenate(rows_i), np.concatenate(cols_i))), shape=(offset, n_x))
    return a, np.concatenate(rhs), tuple(cones)


def linear_rows(problem: ConicProblem) -> tuple[sp.csc_matrix, FloatArray, sp.csc_matrix, FloatArray]:
    """(A_eq, b_eq, G, h) with A_eq x = b_eq and G x <= h, for QP-only backends."""
    if "soc" in problem.cone_kinds:
        raise CapabilityError("a QP backend got second-order cones; inscribe them first (emgpost.problem.inscribe)")
    kinds = np.concatenate([np.full(c.dim * c.count, c.kind) for c in problem.cones]) if problem.cones else np.array([])
    a = sp.csr_matrix(problem.A)
    eq, ineq = np.flatnonzero(kinds == "zero"), np.flatnonzero(kinds == "nonneg")
    b = np.asarray(problem.b)
    return sp.csc_matrix(a[eq]), b[eq], sp.csc_matrix(a[ineq]), b[ineq]


def apply_settings(target: object, options: Mapping[str, Any], backend: str) -> None:
    """Set each option as an attribute of a backend's settings object, with clear errors."""
    for key, value in options.items():
        if not hasattr(target, key):
            names = [n for n in dir(target) if not n.startswith("_")]
            hint = did_you_mean(key, names)
            raise UsageError(
                f"--solver-option {key}: {backend} has no setting {key!r}{hint}; see the {backend} documentation "
                "for valid settings"
            )
        try:
            setattr(target, key, value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise UsageError(f"{backend} setting {key}={value!r} is invalid: {exc}") from None


# --------------------------------------------------------------------------- what every solver backend shares

T = TypeVar("T")


def run_native(backend: str, n_var: int, call: Callable[[], T]) -> tuple[T, float]:
    """``call()`` (a native solver's setup and solve) and its wall-clock seconds.

    A native failure becomes a ``SolverError`` naming the backend: pyo3 raises ``PanicException``, a
    ``BaseException``, on a Rust panic, so everything but an interrupt or an exit is caught.
    """
    start = time.perf_counter()
    try:
        value = call()
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt | SystemExit):
            raise
        raise SolverError(f"{backend} failed on a problem with {n_var} unknowns: {type(exc).__name__}: {exc}") from exc
    return value, time.perf_counter() - start


def native_solution(
    backend: str,
    native: object,
    statuses: Mapping[Status, tuple[str, ...]],
    x: Any,
    *,
    iterations: int,
    solve_time: float,
    usable: frozenset[Status] = frozenset({Status.SOLVED}),
    warm_started: bool = False,
) -> Solution:
    """A backend's ``Solution``: its native status by name (``str(native)``'s last dotted part, e.g.
    ``PIQP_SOLVED`` of ``Status.PIQP_SOLVED``) found in ``statuses`` (our status -> the native names it
    stands for; a name not listed is ``FAILED``), and the primal ``x`` only when the status is ``usable``."""
    text = str(native).split(".")[-1]
    status = next((ours for ours, names in statuses.items() if text in names), Status.FAILED)
    return Solution(
        x=np.array(x, dtype=np.float64) if status in usable else None,
        status=status,
        backend=backend,
        status_text=text,
        iterations=iterations,
        solve_time=solve_time,
        warm_started=warm_started,
    )
