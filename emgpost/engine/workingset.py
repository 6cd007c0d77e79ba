"""The rows a working-set solve hands its backend: whole cones or single rows of a subset of samples, and
tangent-plane cuts for a backend without second-order cones (:func:`emgpost.engine.solve.solve_constrained`).

A subset's feasible set contains the full one, so a subset optimum that meets every row is the optimum of
the full problem; a cut holds on the whole cone, so a cut problem is a relaxation of the true one.
"""

from __future__ import annotations

import math

import numpy as np

from emgpost.types import ConeBlock, FloatArray, IntArray

__all__ = ["CutSet", "WorkingSet", "pick", "restrict"]


class WorkingSet:
    """The rows of one block handed to the solver: whole cones, or single non-negative rows."""

    def __init__(self, blk: ConeBlock) -> None:
        self.blk = blk
        self.rows = blk.kind == "nonneg" and blk.rows_per_sample > 1
        self.entries = np.zeros(blk.samples.shape[0], bool)  # cones (or any row of the entry) chosen
        self.flat = np.zeros(0, np.int64)  # chosen rows as entry * m + row (``rows`` only)

    @classmethod
    def everything(cls, blk: ConeBlock) -> WorkingSet:
        ws = cls(blk)
        ws.entries[:] = True
        ws.rows = False
        return ws

    def add(self, chosen: np.ndarray, e: FloatArray, below: float) -> int:
        """Add the entries ``chosen`` (bool, (k,)): for row blocks their rows with slack < ``below``
        and at least their worst row, given the block's errors ``e`` (d, k). Returns how many were new."""
        idx = np.flatnonzero(chosen)
        if not len(idx):
            return 0
        if not self.rows:
            new = int(np.count_nonzero(~self.entries[idx]))
            self.entries[idx] = True
            return new
        m = self.blk.rows_per_sample
        sl = self.blk.slack_cols(e[:, idx], idx)  # (m, len(idx))
        pick = sl < below
        pick[np.argmin(sl, axis=0), np.arange(len(idx))] = True
        r, c = np.nonzero(pick)
        flat = np.unique(idx[c] * m + r)
        before = len(self.flat)
        self.flat = np.union1d(self.flat, flat)
        self.entries[idx] = True
        return len(self.flat) - before

    def refine(self, margin: FloatArray, e: FloatArray, below: float, spacing: int) -> int:
        """Add ``pick``'s choice of the entries with ``margin`` < ``below``."""
        return self.add(pick(margin, below, spacing), e, below)


class CutSet:
    """Tangent planes of one second-order-cone block: the cone for a backend without cones.

    The slack s = h - G e must satisfy ||s_v|| <= s_0 (s_v: rows 1..). For any
    unit g, gᵀ s_v <= ||s_v||, so the cut gᵀ s_v <= s_0, one non-negative row
    (h_0 - gᵀ h_v) - (G_0 - gᵀ G_v) e >= 0, holds on the whole cone: cuts only
    ever remove points outside it. At a point outside the cone the cut with
    g = s_v/||s_v|| (the tangent plane where the point's direction meets the
    cone) removes that point.
    """

    def __init__(self, blk: ConeBlock, fan: float = 0.5, prune_above: float | None = None) -> None:
        self.blk = blk
        self.fan = fan
        self.prune_above = prune_above
        self.entries = np.zeros(blk.samples.shape[0], bool)  # entries with at least one cut
        self.ent = np.zeros(0, np.int64)  # entry of each cut
        self.dirs = np.zeros((0, blk.rows_per_sample - 1))  # its unit direction g

    @property
    def cut_count(self) -> int:
        return int(self.ent.shape[0])

    def add(self, chosen: np.ndarray, e: FloatArray, below: float) -> int:
        """A cut at each entry ``chosen`` (bool, (k,)) in the direction of its slack for the errors ``e`` (d, k)."""
        idx = np.flatnonzero(chosen)
        if not len(idx):
            return 0
        sl = self.blk.slack_cols(e[:, idx], idx)
        v = sl[1:]
        norm = np.sqrt(np.einsum("mk,mk->k", v, v))
        ok = norm > 0  # at the cone's axis every direction is as good: none is added
        g = (v[:, ok] / norm[ok]).T
        new_ent, new_dirs = [idx[ok]], [g]
        if self.fan and len(g) and g.shape[1] > 1:
            # The point lies in a cell of the cuts so far whose half-width angle is about
            # sqrt(2 eps) (eps: relative violation); planes at ±beta around g as well split
            # that cell in four, not two, so the violation falls ~16x per round, not ~4x.
            with np.errstate(divide="ignore", invalid="ignore"):
                eps = norm[ok] / sl[0, ok] - 1.0
            far = np.flatnonzero(np.isfinite(eps) & (eps > 0))
            if len(far):
                beta = np.minimum(np.sqrt(2.0 * eps[far]) * self.fan, math.pi / 4)
                basis = _tangent_basis(g[far])  # (k, D-1, D)
                ring = np.concatenate(
                    [
                        np.cos(beta)[:, None, None] * g[far][:, None, :] + sgn * np.sin(beta)[:, None, None] * basis
                        for sgn in (1.0, -1.0)
                    ],
                    axis=1,
                )  # (k, 2(D-1), D)
                new_ent.append(np.repeat(idx[ok][far], ring.shape[1]))
                new_dirs.append(ring.reshape(-1, g.shape[1]))
        self.ent = np.concatenate([self.ent, *new_ent])
        self.dirs = np.concatenate([self.dirs, *new_dirs])
        self.entries[idx] = True
        return int(np.count_nonzero(ok))

    def prune(self, e: FloatArray, above: float) -> None:
        """Drop the cuts with slack > ``above`` for the block's errors ``e`` (d, k).

        A cut inactive at the current optimum can go without moving that optimum
        (a strictly convex cost), so J still only grows as cuts are added, and the
        problem stays the size of what is active instead of every cut ever made.
        """
        if not self.cut_count or self.prune_above is None:
            return
        blk, ent, g = self.blk, self.ent, self.dirs
        sl = blk.slack_cols(e[:, ent], ent)  # (m, c)
        slack = sl[0] - np.einsum("vc,cv->c", sl[1:], g)
        keep = slack <= above
        self.ent, self.dirs = ent[keep], g[keep]

    def refine(self, margin: FloatArray, e: FloatArray, below: float, spacing: int) -> int:
        """Cuts where ``margin`` < ``below``: at every entry already cut, and ``pick``'s choice of the others."""
        if self.prune_above is not None:
            self.prune(e, self.prune_above)
        return self.add(pick(margin, below, spacing) | (self.entries & (margin < below)), e, below)

    def block(self, samples: IntArray) -> ConeBlock:
        """The cuts as a non-negative block, one row per cut, samples renumbered to positions in ``samples``."""
        blk, ent, g = self.blk, self.ent, self.dirs
        if blk.shared_G is not None:
            rows = blk.shared_G[0][None, :] - g @ blk.shared_G[1:]  # (c, d)
        else:
            ga = blk.G[ent]
            rows = ga[:, 0, :] - np.einsum("cv,cvd->cd", g, ga[:, 1:, :])
        ha = blk.h[ent]
        h = ha[:, 0] - np.einsum("cv,cv->c", g, ha[:, 1:])
        return ConeBlock(
            kind="nonneg",
            label=blk.label,
            samples=np.searchsorted(samples, blk.samples[ent]),
            G=rows[:, None, :],
            h=h[:, None],
        )


def _tangent_basis(g: FloatArray) -> FloatArray:
    """Orthonormal bases (k, D-1, D) of the complements of the unit vectors ``g`` (k, D), by Householder reflections."""
    k, dim = g.shape
    w = g.copy()
    w[:, 0] += np.where(g[:, 0] >= 0, 1.0, -1.0)
    h = np.eye(dim)[None] - 2.0 * w[:, :, None] * w[:, None, :] / np.einsum("kd,kd->k", w, w)[:, None, None]
    return np.transpose(h[:, :, 1:], (0, 2, 1))


def restrict(blocks: tuple[ConeBlock, ...], sets: list[WorkingSet | CutSet]) -> tuple[tuple[ConeBlock, ...], IntArray]:
    """The chosen rows as blocks over the chosen samples, renumbered 0.. in sample order."""
    used = []
    for blk, ws in zip(blocks, sets, strict=True):
        if isinstance(ws, CutSet):
            used.append(blk.samples[ws.ent])
        else:
            used.append(blk.samples[ws.flat // blk.rows_per_sample] if ws.rows else blk.samples[ws.entries])
    samples = np.unique(np.concatenate(used)) if used else np.zeros(0, np.int64)
    out = []
    for blk, ws in zip(blocks, sets, strict=True):
        if isinstance(ws, CutSet):
            out.append(ws.block(samples))
        elif ws.rows:
            m = blk.rows_per_sample
            ent, row = ws.flat // m, ws.flat % m
            out.append(
                ConeBlock(
                    kind=blk.kind,
                    label=blk.label,
                    samples=np.searchsorted(samples, blk.samples[ent]),
                    G=blk.G[ent, row][:, None, :],
                    h=blk.h[ent, row][:, None],
                )
            )
        else:
            idx = np.flatnonzero(ws.entries)
            out.append(blk.take(idx, np.searchsorted(samples, blk.samples[idx])))
    return tuple(out), samples


def pick(score: FloatArray, below: float, spacing: int) -> np.ndarray:
    """Entries with ``score < below``: the worst of each run of neighbours, and every ``spacing``-th."""
    bad = np.flatnonzero(score < below)
    out = np.zeros(score.shape[0], bool)
    if not len(bad):
        return out
    out[bad[::spacing]] = True
    run = np.cumsum(np.r_[True, np.diff(bad) > 1]) - 1
    order = np.lexsort((score[bad], run))  # by run, then by score: the first of each run is its worst
    first = order[np.r_[True, np.diff(run[order]) > 0]]
    out[bad[first]] = True
    return out
