"""Inverse kinematics along a path and the figures of the robot certificate.

The IK is damped least squares (Levenberg-Marquardt on the pose error):
``dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e``, with ``e`` the position error and, where the
orientation was fitted, the rotation vector of R* Rᵀ. It is solved one
sample after the other along the path ("keys", at most ``MAX_KEYS``), each
seeded from the one before (the first from the robot's home), so the path
stays on one branch; on a long path a second level of keys, one every
``KEY_STEP`` samples, is converged at once from their interpolation; every
other point (each demonstrated sample, each point of the 1 kHz grid) is then
seeded from the keys' cubic interpolation in the path parameter and converged
with all points at once. A seed that close
converges to the same branch in two or three undamped steps.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from emgpost.engine.kinematics import Chain, fk, pinocchio, rotvec
from emgpost.types import FloatArray, IntArray

if TYPE_CHECKING:  # imported where a robot job interpolates, not by every job's pipeline import
    from scipy.interpolate import CubicSpline

MAX_KEYS = 2000  # samples solved one after the other; the rest converge from the keys' interpolation at once
KEY_STEP = 30  # samples between the keys that seed the rest, at most (30 ms at 1 kHz): see along
RESIDUAL_M = 1e-6  # an IK that leaves more than this [m] (or [rad]) did not reach the pose: outside the workspace
SINGULAR_MIN = 1e-2  # smallest singular value of the held rows of J below which a sample is called singular
STEP_MAX = 0.2  # rad (or m) per iteration at most, so a damped step cannot jump to another branch


@dataclass(frozen=True, slots=True)
class Targets:
    """The poses to reach, in the demonstration's frame: positions (n, 3) and, if fitted, rotations (n, 3, 3)."""

    p: FloatArray
    r: FloatArray | None = None

    def take(self, idx: Any) -> Targets:
        return Targets(self.p[idx], None if self.r is None else self.r[idx])


Pose = tuple[FloatArray, FloatArray, FloatArray]  # fk's position, rotation and Jacobian at some q


def error(chain: Chain, q: FloatArray, tg: Targets) -> tuple[FloatArray, FloatArray, Pose]:
    """Pose error (n, 3 or 6), the Jacobian's held rows (n, 3 or 6, k) at ``q``, and fk's figures there."""
    p, r, jac = fk(chain, q)
    assert jac is not None
    e = tg.p - p
    if tg.r is None:
        return e, jac[:, :3, :], (p, r, jac)
    w = rotvec(tg.r @ np.transpose(r, (0, 2, 1)))
    return np.concatenate([e, w], axis=1), jac, (p, r, jac)


def _step(e: FloatArray, jac: FloatArray, damping: float) -> FloatArray:
    m = e.shape[1]
    a = jac @ np.transpose(jac, (0, 2, 1)) + (damping * damping) * np.eye(m)
    dq = np.einsum("nmk,nm->nk", jac, np.linalg.solve(a, e[:, :, None])[:, :, 0])
    big = np.abs(dq).max(axis=1, keepdims=True)
    return cast(FloatArray, dq * np.minimum(1.0, STEP_MAX / np.maximum(big, 1e-300)))


BLOCK = 16_384  # points evaluated at a time: their arrays stay in cache, so the time grows linearly with the points


@dataclass(frozen=True, slots=True)
class Reached:
    """Joint positions and, at each, how well the tool reaches its target and how far the arm is from a singularity."""

    q: FloatArray  # (n, k)
    residual_m: FloatArray  # (n,)
    residual_rad: FloatArray | None  # (n,), None for position only
    manipulability: FloatArray  # (n,) Yoshikawa's sqrt(det(J Jᵀ)) of the held rows
    sigma_min: FloatArray  # (n,) smallest singular value of the held rows of J


def _summary(pose: Pose, tg: Targets | None, n: int) -> tuple[FloatArray, FloatArray | None, FloatArray, FloatArray]:
    p, r, jac = pose
    held = jac if tg is None or tg.r is not None else jac[:, :3, :]  # the rows the IK holds (all on a joint demo)
    res_r: FloatArray | None
    if tg is None:
        res_m, res_r = np.zeros(n), np.zeros(n)
    else:
        res_m = np.linalg.norm(tg.p - p, axis=1)
        res_r = None if tg.r is None else np.linalg.norm(rotvec(tg.r @ np.transpose(r, (0, 2, 1))), axis=1)
    # singular values from the eigenvalues of J Jᵀ (m x m, m = 3 or 6): a third of the SVD's time, and exact
    # enough for a threshold of 1e-2 (a σ of 1e-8 is still resolved)
    ev = np.linalg.eigvalsh(held @ np.transpose(held, (0, 2, 1)))[:, ::-1]
    sv = np.sqrt(np.maximum(ev, 0.0))
    return res_m, res_r, np.prod(sv, axis=1), np.asarray(sv[:, -1], dtype=np.float64)


def blocks(n: int) -> list[slice]:
    """The slices of ``n`` points taken ``BLOCK`` at a time."""
    return [slice(i, min(n, i + BLOCK)) for i in range(0, max(n, 1), BLOCK)]


def _joined(q: FloatArray, parts: list[tuple[FloatArray, FloatArray | None, FloatArray, FloatArray]]) -> Reached:
    res_r = None if parts[0][1] is None else np.concatenate([p[1] for p in parts if p[1] is not None])
    return Reached(
        q=q,
        residual_m=np.concatenate([p[0] for p in parts]),
        residual_rad=res_r,
        manipulability=np.concatenate([p[2] for p in parts]),
        sigma_min=np.concatenate([p[3] for p in parts]),
    )


def converge(chain: Chain, q: FloatArray, tg: Targets, *, iterations: int = 8, damping: float = 1e-6) -> Reached:
    """Gauss-Newton steps from ``q`` (a close seed) until each point is at 1e-12, block by block.

    A point that has converged leaves the block's working set, so the last step is paid only by the points that
    still need it (a farther seed, a sharper turn), not by all of them.
    """
    q = np.array(q, dtype=np.float64)
    n = len(q)
    res_m, res_r = np.empty(n), (None if tg.r is None else np.empty(n))
    manip, smin = np.empty(n), np.empty(n)
    for b in blocks(n):
        active = np.arange(b.start, b.stop)
        for it in range(iterations + 1):
            sub = tg.take(active)
            e, jac, pose = error(chain, q[active], sub)
            done = np.abs(e).max(axis=1) < 1e-12 if it < iterations else np.ones(len(active), bool)
            if done.any():
                fin = active[done]
                p, r, j = pose
                m, rr, mn, sm = _summary((p[done], r[done], j[done]), sub.take(done), int(done.sum()))
                res_m[fin], manip[fin], smin[fin] = m, mn, sm
                if res_r is not None and rr is not None:
                    res_r[fin] = rr
            keep = ~done
            if not keep.any():
                break
            q[active[keep]] += _step(e[keep], jac[keep], damping)
            active = active[keep]
    return Reached(q=q, residual_m=res_m, residual_rad=res_r, manipulability=manip, sigma_min=smin)


def reached(chain: Chain, q: FloatArray, tg: Targets | None) -> Reached:
    """The same figures at given joint positions (a joint demo's fitted path: ``tg`` None, nothing to reach)."""
    q = np.asarray(q, dtype=np.float64)
    parts = []
    for b in blocks(len(q)):
        p, r, jac = fk(chain, q[b])
        assert jac is not None
        parts.append(_summary((p, r, jac), None if tg is None else tg.take(b), len(q[b])))
    return _joined(q, parts)


def sequential(chain: Chain, tg: Targets, seed: FloatArray) -> FloatArray:
    """IK at each target in order, each from the previous solution (the first from ``seed``).

    One configuration at a time, so through Pinocchio's own calls (about 10 µs a step, against 150 µs for
    the vectorised form on one point), in the chain's root frame.
    """
    pin = pinocchio()
    model, data, fid = chain.model, chain.model.createData(), chain.frame_id
    rb, pb = chain.base[:3, :3], chain.base[:3, 3]
    tp = tg.p @ rb.T + pb
    tr = None if tg.r is None else rb @ tg.r
    m = 3 if tr is None else 6
    n = tp.shape[0]
    out = np.empty((n, chain.dof))
    q = np.array(seed, dtype=np.float64)
    eye = np.eye(m)
    e = np.empty(m)
    for i in range(n):
        limit = 400 if i == 0 else 60
        for it in range(limit):
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
            pin.updateFramePlacement(model, data, fid)
            pose = data.oMf[fid]
            e[:3] = tp[i] - pose.translation
            if tr is not None:
                e[3:] = pin.log3(tr[i] @ pose.rotation.T)
            else:
                jac = jac[:3]
            err = float(np.abs(e).max())
            if err < 1e-12:
                break
            # damped far from the pose (robust from home, or outside the workspace), undamped near it (exact)
            lam = 1e-2 if err > 1e-3 and it < limit - 10 else 1e-6
            dq = jac.T @ np.linalg.solve(jac @ jac.T + (lam * lam) * eye, e)
            big = float(np.abs(dq).max())
            q = q + (dq * (STEP_MAX / big) if big > STEP_MAX else dq)
        out[i] = q
    return out


def keys_of(n: int, count: int = MAX_KEYS) -> Any:
    """Indices of ``count`` samples evenly spread over ``n`` (all of them if there are fewer), ends included."""
    if n <= count:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, count).round().astype(np.int64))


def along(chain: Chain, u: FloatArray, tg: Targets, seed: FloatArray) -> tuple[FloatArray, CubicSpline]:
    """Joint positions at path parameters ``u`` (increasing) reaching ``tg``, on the branch of ``seed``.

    Returns them and the keys' interpolant q(u), the seed of any other point of the same path. Past
    ``MAX_KEYS * KEY_STEP`` samples the keys solved in sequence are more than ``KEY_STEP`` samples apart; a second
    level of keys, one every ``KEY_STEP`` samples, is then converged at once from their interpolation, and seeds
    everything else: every point starts as close to its solution as on a short demonstration, so the time per
    sample does not grow with the length.
    """
    from scipy.interpolate import CubicSpline

    u = np.asarray(u)
    k = keys_of(len(u), MAX_KEYS)
    qk = sequential(chain, tg.take(k), seed)
    if len(k) < 2:
        return qk, CubicSpline(np.array([u[0], u[0] + 1.0]), np.vstack([qk, qk]), axis=0)
    interp = CubicSpline(u[k], qk, axis=0)
    if len(k) == len(u):
        return qk, interp
    fine = keys_of(len(u), max(len(k), -(-len(u) // KEY_STEP)))
    if len(fine) > len(k):
        interp = CubicSpline(u[fine], converge(chain, interp(u[fine]), tg.take(fine)).q, axis=0)
    return converge(chain, interp(u), tg).q, interp


@dataclass(frozen=True, slots=True)
class Figures:
    """Per-point figures of a joint path (n points)."""

    residual_m: FloatArray  # (n,)
    residual_rad: FloatArray | None  # (n,), None for position only
    margin: FloatArray  # (n, k) distance to the nearer position limit [rad or m], negative outside
    speed: FloatArray  # (n, k) |q̇| / limit
    accel: FloatArray | None  # (n, k) |q̈| / limit, None where no acceleration limit is published
    manipulability: FloatArray  # (n,) Yoshikawa's sqrt(det(J Jᵀ)) of the held rows
    sigma_min: FloatArray  # (n,) smallest singular value of the held rows of J


def figures(chain: Chain, at: Reached, qd: FloatArray, qdd: FloatArray) -> Figures:
    """Residuals, limit margins, speed and acceleration ratios, manipulability of the joint path ``at``.

    Block by block, as :func:`converge`: on a long path the (n, k) arrays outgrow the cache, and one pass over
    each block costs the same per point whatever the length.
    """
    q, n = at.q, len(at.q)
    acc = None
    if chain.amax is not None and np.isfinite(chain.amax).any():
        acc = np.empty_like(qdd)
    margin, speed = np.empty_like(q), np.empty_like(qd)
    for b in blocks(n):
        np.minimum(q[b] - chain.lower, chain.upper - q[b], out=margin[b])
        np.divide(np.abs(qd[b]), chain.vmax, out=speed[b])
        if acc is not None and chain.amax is not None:
            np.divide(np.abs(qdd[b]), chain.amax, out=acc[b])
    return Figures(
        residual_m=at.residual_m,
        residual_rad=at.residual_rad,
        margin=margin,
        speed=speed,
        accel=acc,
        manipulability=at.manipulability,
        sigma_min=at.sigma_min,
    )


def rate_blocks(
    q: FloatArray, t: FloatArray, *, still_zero: bool = False
) -> Iterator[tuple[slice, FloatArray, FloatArray]]:
    """(block, q̇, q̈ of its points) of a densely sampled path, block by block: second-order differences on its
    own, possibly uneven, grid.

    Each block is differenced with the three neighbours on either side that a second difference of a first one
    reads (at an end of the path, three one-sided), so every figure is that of one pass over the whole path, bit
    for bit, at a cost per point that does not grow with its length (whole (n, k) passes outgrow the cache).
    ``still_zero``: where two samples share a time (the law holds still) a rate is not a motion and counts as
    zero instead of an infinity or NaN.
    """
    n = len(t)
    if n < 3:
        z = np.zeros_like(q)
        yield slice(0, n), z, z
        return
    q, t = np.asarray(q, dtype=np.float64), np.asarray(t, dtype=np.float64)
    for b in blocks(n):
        lo, hi = max(0, b.start - 3), min(n, b.stop + 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            d1 = np.gradient(q[lo:hi], t[lo:hi], axis=0, edge_order=2)
            d2 = np.gradient(d1, t[lo:hi], axis=0, edge_order=2)
        inner = slice(b.start - lo, b.stop - lo)
        qd, qdd = d1[inner], d2[inner]
        if still_zero:
            for part in (qd, qdd):
                part[~np.isfinite(part)] = 0.0
        yield b, qd, qdd


def derivatives(q: FloatArray, t: FloatArray, *, still_zero: bool = False) -> tuple[FloatArray, FloatArray]:
    """q̇ and q̈ of a densely sampled path, the whole of them (:func:`rate_blocks`)."""
    if len(t) < 3:
        z = np.zeros_like(q)
        return z, z
    q = np.asarray(q, dtype=np.float64)
    qd, qdd = np.empty_like(q), np.empty_like(q)
    for b, d1, d2 in rate_blocks(q, t, still_zero=still_zero):
        qd[b], qdd[b] = d1, d2
    return qd, qdd


@dataclass(frozen=True, slots=True)
class Worst:
    """One (n, k) figure reduced per point: the worst joint's value and index at each point, (n,) each."""

    value: FloatArray
    joint: IntArray

    @classmethod
    def empty(cls, n: int) -> Worst:
        return cls(np.empty(n), np.empty(n, dtype=np.int64))

    def put(self, b: slice, values: FloatArray, *, smallest: bool) -> None:
        j = np.argmin(values, axis=1) if smallest else np.argmax(values, axis=1)
        self.joint[b] = j
        self.value[b] = np.take_along_axis(values, j[:, None], axis=1)[:, 0]

    def worst(self, *, smallest: bool) -> tuple[int, int]:
        """(point, joint) of the worst entry, the first in row-major order as numpy's argmin/argmax of the whole."""
        i = int(np.argmin(self.value) if smallest else np.argmax(self.value))
        return i, int(self.joint[i])


@dataclass(frozen=True, slots=True)
class Scan:
    """A joint path's limit margin, speed and acceleration ratios, reduced per point block by block (no (n, k)
    figure is kept): what the certificate needs of :class:`Figures`, and the speed ratios of a few rows."""

    margin: Worst  # the smallest distance to a position limit [rad or m]
    speed: Worst  # the largest |q̇| / limit
    accel: Worst | None  # the largest |q̈| / limit (non-finite counted 0), None where no limit is published
    speed_rows: FloatArray | None = None  # (len(keep), k) |q̇| / limit at the rows asked for (plots)


Rates = Iterable[tuple[slice, FloatArray, FloatArray]]  # (block, q̇, q̈ of its points), as rate_blocks yields them


def scan(chain: Chain, q: FloatArray, rates: Rates, keep: IntArray | None = None) -> Scan:
    """The :class:`Scan` of joint positions ``q`` with their ``rates``: the numbers of :func:`figures`, per point;
    ``keep``: the (increasing) rows whose speed ratios are kept whole."""
    n = len(q)
    margin, speed = Worst.empty(n), Worst.empty(n)
    accel = Worst.empty(n) if chain.amax is not None and np.isfinite(chain.amax).any() else None
    rows = None if keep is None else np.empty((len(keep), q.shape[1]))
    for b, qd, qdd in rates:
        qb = q[b]
        margin.put(b, np.minimum(qb - chain.lower, chain.upper - qb), smallest=True)
        s = np.abs(qd) / chain.vmax
        speed.put(b, s, smallest=False)
        if rows is not None and keep is not None:
            lo, hi = np.searchsorted(keep, [b.start, b.stop])
            rows[lo:hi] = s[keep[lo:hi] - b.start]
        if accel is not None and chain.amax is not None:
            a = np.abs(qdd) / chain.amax
            accel.put(b, np.where(np.isfinite(a), a, 0.0), smallest=False)
    return Scan(margin=margin, speed=speed, accel=accel, speed_rows=rows)
