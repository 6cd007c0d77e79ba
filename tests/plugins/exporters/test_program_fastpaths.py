"""The via-point reduction's fast paths give the plain evaluation's bits: the packed sample-major record that
scattered samples read their rows from, the run of consecutive samples the chords' shortfalls are evaluated as,
the slerp arc found once per segment, each blend's triangle found once, and the partial re-check of the
interpolating model; and so the same chords, blends and SPLINE points."""

from __future__ import annotations

import numpy as np
import pytest

from emgpost.export import margins, paths, viapoints
from emgpost.export.margins import SampleConstraints
from emgpost.export.paths import OrientationConstraints, ProgramPath
from emgpost.types import ConeBlock

PLAIN = {"PACKED_FROM": 10**12}  # margins: every read from the sample-minor arrays


def _unit_rows(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    g = rng.normal(size=shape)
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def _rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]


def sample_rows(pos: np.ndarray, rng: np.random.Generator) -> SampleConstraints:
    """Around a path: a slab of its own rows on every sample, a rotated ball on every other, a shared box on a
    third, and a shared cone on a few (blocks that constrain some samples only), each holding the path."""
    n, d = pos.shape
    target = pos + rng.normal(0, 2e-4, (n, d))
    e = pos - target
    g = _unit_rows(rng, (n, 2, d))
    h = np.abs(np.einsum("nkd,nd->nk", g, e)) + rng.uniform(1e-3, 3e-3, (n, 2))
    odd = np.arange(1, n, 2)
    ball = np.zeros((len(odd), d + 1, d))
    ball[:, 1:] = -_rotations(rng, len(odd))
    ball_h = np.zeros((len(odd), d + 1))
    ball_h[:, 0] = np.linalg.norm(e[odd], axis=1) + rng.uniform(1e-3, 4e-3, len(odd))
    third = np.arange(0, n, 3)
    box = np.vstack([np.eye(d), -np.eye(d)])
    few = np.arange(5, n, 7)
    cone = np.vstack([[0.0, 0.0, -1.0], -np.eye(d)[:2], [0.0, 0.0, 0.0]])[:3]
    blocks = (
        ConeBlock(label="slab", kind="nonneg", samples=np.arange(n), G=np.concatenate([g, -g], 1), h=np.hstack([h, h])),
        ConeBlock(label="ball", kind="soc", samples=odd, G=ball, h=ball_h),
        ConeBlock(
            label="box",
            kind="nonneg",
            samples=third,
            G=np.broadcast_to(box, (len(third), 6, d)),
            h=np.full((len(third), 6), 4e-3),
        ),
        ConeBlock(
            label="cone",
            kind="soc",
            samples=few,
            G=np.broadcast_to(cone, (len(few), 3, d)),
            h=np.full((len(few), 3), 5e-3),
        ),
    )
    return SampleConstraints.of(blocks, target)


def demo(n: int = 3000, seed: int = 3, *, orientation: bool = True) -> viapoints.Demands:
    """A wiggly path with a tool that turns along it, and its sample rows, position and orientation."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    pos = 0.2 * np.column_stack([np.cos(7 * t), np.sin(11 * t), t + 0.05 * np.sin(40 * t)])
    pos[n // 3 : n // 3 + 40] = pos[n // 3]  # the tool stands still a while
    cons = sample_rows(pos, rng)
    quat = ocons = None
    if orientation:
        a, b = 2.0 * t + 0.3 * np.sin(9 * t), 0.4 * np.sin(5 * t)
        quat = np.column_stack(
            [
                np.sin(b / 2) * np.cos(a / 2),
                np.sin(b / 2) * np.sin(a / 2),
                np.cos(b / 2) * np.sin(a / 2),
                np.cos(b / 2) * np.cos(a / 2),
            ]
        )
        q_ref = np.array([0.0, 0.0, 0.0, 1.0])
        rpy = paths.local_rpy_near(q_ref, quat, np.zeros((n, 3))) + rng.normal(0, 1e-3, (n, 3))
        box = np.vstack([np.eye(3), -np.eye(3)])
        oblock = ConeBlock(
            label="box", kind="nonneg", samples=np.arange(n), G=np.broadcast_to(box, (n, 6, 3)), h=np.full((n, 6), 0.02)
        )
        ocons = OrientationConstraints(constraints=SampleConstraints.of((oblock,), rpy), q_ref=q_ref)
    return viapoints.demands(
        pos,
        t,
        cons,
        safety=2e-4,
        resolution=1e-5,
        chord_share=0.5,
        quat=quat,
        ocons=ocons,
        orientation_safety=1e-5,
        grid=1e-5,
    )


def plain(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every fast path off: rows from the arrays, listed samples as listed, a slerp arc per row."""
    for name, value in PLAIN.items():
        monkeypatch.setattr(margins, name, value)
    monkeypatch.setattr(viapoints, "RUN_SPAN", 0.0)
    monkeypatch.setattr(paths, "slerp_of_segments", lambda qa, qb, seg, f: paths.slerp(qa[seg], qb[seg], f))


def same(a: object, b: object) -> bool:
    x, y = np.asarray(a), np.asarray(b)
    return x.shape == y.shape and x.dtype == y.dtype and x.tobytes() == y.tobytes()


def test_scattered_rows_from_the_packed_record_are_the_same_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(1)
    dm = demo(2000, orientation=False)
    cons, n = dm.cons, dm.cons.n
    kept = [a.copy() for r in cons.rows for a in (r.has, r.ht, r.gt)] + [cons.target.copy()]
    strided = np.arange(3, n, 16)
    scattered = np.sort(rng.choice(n, 900, replace=False))
    shuffled = rng.permutation(n)[:700]  # not in order, a sample twice
    shuffled[1] = shuffled[0]
    p = dm.pos + rng.normal(0, 2e-3, dm.pos.shape)
    tri = dm.pos[None] + rng.normal(0, 2e-3, (3, n, 3))
    direction = _unit_rows(rng, (2, len(scattered), 3))

    def compute() -> list[np.ndarray]:
        out = [cons.margin(j, p[j]) for j in (strided, scattered, shuffled)]
        out.append(cons.margin(scattered, tri[:, scattered]))
        out.append(cons.reach(scattered, p[scattered], direction, dm.req[scattered]))
        return out

    fast = compute()
    assert cons._pack and cons._pack[0].shape[0] == n  # the record was read
    plain(monkeypatch)
    slow = compute()
    assert (fast[1] < 0).any() and (fast[1] > 0).any() and np.isinf(fast[-1]).any() and np.isfinite(fast[-1]).any()
    assert all(same(a, b) for a, b in zip(fast, slow, strict=True))
    after = [a for r in cons.rows for a in (r.has, r.ht, r.gt)] + [cons.target]
    assert all(same(a, b) for a, b in zip(kept, after, strict=True))  # building the record changed no input


def test_listed_samples_as_one_run_are_the_same_shortfalls(monkeypatch: pytest.MonkeyPatch) -> None:
    """The interiors of adjacent chords, listed in order or not, and a list whose gaps (evaluated on the first
    chord, and then dropped) would be the worst samples by far if they leaked."""
    dm = demo(2500)
    n = dm.cons.n
    cuts = np.array([0, 300, 301, 650, 1200, 1900, n - 1])
    A, B = cuts[:-1], cuts[1:]
    order = np.array([3, 0, 5, 1, 4, 2])  # chords listed out of order, as a split level lists them
    cases = []
    for sel in (np.arange(len(A)), order, np.array([4, 5])):
        j, seg = viapoints._ranges(A[sel], B[sel])
        cases.append((j, sel[seg]))
    j, seg = viapoints._ranges(A[[0, 4]], B[[0, 4]])  # far apart: as listed
    cases.append((j, np.array([0, 4])[seg]))

    def compute() -> list[np.ndarray]:
        return [viapoints._shortfall(dm, A, B, j, seg) for j, seg in cases]

    fast = compute()
    plain(monkeypatch)
    slow = compute()
    gaps = viapoints._shortfall(dm, A, B, np.array([300, 650]), np.array([0, 0]))
    assert gaps.max() > max(f.max() for f in fast)  # on the first chord the gap samples would be the worst
    assert all(same(a, b) for a, b in zip(fast, slow, strict=True))


def test_slerp_of_segments_is_the_slerp_of_each_row() -> None:
    rng = np.random.default_rng(4)
    qa, qb = _unit_rows(rng, (30, 4)), _unit_rows(rng, (30, 4))
    qb[3] = qa[3]  # no angle
    qb[4] = -qa[4]  # the other hemisphere
    seg = rng.integers(0, 30, 5000)
    f = rng.uniform(size=5000)
    assert same(paths.slerp_of_segments(qa, qb, seg, f), paths.slerp(qa[seg], qb[seg], f))


@pytest.mark.parametrize("orientation", [True, False])
def test_reduction_is_the_same_with_and_without_the_fast_paths(
    monkeypatch: pytest.MonkeyPatch, orientation: bool
) -> None:
    def compute() -> list[np.ndarray]:
        dm = demo(4000, orientation=orientation)  # a new record each time: nothing read from the other run
        out = [np.asarray(viapoints.chords(dm))]
        for model in ("blended-lines", "interpolating"):
            vp = viapoints.reduce(dm, model=model, blend_cap=0.01)
            out += [vp.index, vp.points, vp.blend, vp.stop, vp.check.position]
            if orientation:
                assert vp.check.orientation is not None
                out.append(vp.check.orientation)
        return out

    fast = compute()
    assert 10 < len(fast[0]) < 1000  # a real reduction: many chords split, most samples dropped
    plain(monkeypatch)
    slow = compute()
    assert all(same(a, b) for a, b in zip(fast, slow, strict=True))


def test_partial_interpolating_check_is_the_full_one_on_its_samples() -> None:
    dm = demo(3000)
    keep = viapoints.chords(dm)
    assert dm.quat is not None and dm.ocons is not None
    stops = np.zeros(len(keep), bool)
    stops[len(keep) // 3] = stops[len(keep) // 2] = True
    path = ProgramPath(
        model="interpolating", points=dm.pos[keep], index=np.asarray(keep), stops=stops, quat=dm.quat[keep]
    )
    full = paths.check(path, dm.cons, dm.pos, dm.u, dm.ocons)
    rng = np.random.default_rng(2)
    block = np.zeros(dm.cons.n, bool)
    block[keep[len(keep) // 3] : keep[len(keep) // 2] + 1] = True  # one SPLINE block and the next one's first sample
    for only in (block, rng.uniform(size=dm.cons.n) < 0.05):
        part = paths.check(path, dm.cons, dm.pos, dm.u, dm.ocons, only=only)
        assert part.orientation is not None and full.orientation is not None
        for a, b in ((part.position, full.position), (part.orientation, full.orientation)):
            assert same(a[only], b[only]) and np.isnan(a[~only]).all()


def test_each_blends_triangle_once_is_the_triangle_of_each_sample() -> None:
    dm = demo(3000, orientation=False)
    keep = np.asarray(viapoints.chords(dm))
    path = ProgramPath(model="blended-lines", points=dm.pos[keep], index=keep)
    path = ProgramPath(model="blended-lines", points=path.points, index=keep, blend=viapoints.blends(dm, path, 0.01))
    foot, _f, _c, zone = paths.blended_images(path, dm.pos)
    j = np.arange(dm.cons.n)
    expected = dm.cons.margin(j, foot)
    z = zone >= 0
    expected[z] = np.minimum(expected[z], dm.cons.margin(j[z], paths.blend_triangle(path, zone[z])).min(axis=0))
    assert z.sum() > 100
    assert same(paths.check(path, dm.cons, dm.pos, dm.u).position, expected)
