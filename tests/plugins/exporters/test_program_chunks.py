"""The program exporters' per-sample work, done a chunk of samples at a time (emgpost.export.margins.CHUNK) so that
a long demonstration stays in cache, gives the same bits as over whole arrays: the margins, reaches, slerps and
images themselves, and the written programs and their certificates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emgpost.export import margins, paths
from emgpost.export.margins import SampleConstraints
from emgpost.export.paths import ProgramPath
from emgpost.jobs import pipeline, plugins
from emgpost.testing.synth import experiment1_demo
from emgpost.types import ConeBlock

from .programs import write_oriented_csv

WHOLE = 10**12  # one chunk: whole arrays, as before
SMALL = 37  # many chunks on a small demo, and none of them a multiple of another size used here


def chunked(monkeypatch: pytest.MonkeyPatch, size: int) -> None:
    monkeypatch.setattr(margins, "CHUNK", size)
    monkeypatch.setattr(paths, "CHUNK", size)


def constraints(n: int, rng: np.random.Generator) -> SampleConstraints:
    """A slab block on every sample (its own rows), a cone on every other, a shared-row box on a third."""
    d = 3
    g = rng.normal(size=(n, 2, d))
    slab = np.concatenate([g, -g], axis=1)
    h = np.abs(rng.normal(0.01, 0.003, (n, 2)))
    odd = np.arange(1, n, 2)
    cone_g = rng.normal(size=(len(odd), 3, d))
    box = np.vstack([np.eye(d), -np.eye(d)])
    third = np.arange(0, n, 3)
    blocks = (
        ConeBlock(label="slab", kind="nonneg", samples=np.arange(n), G=slab, h=np.concatenate([h, h], axis=1)),
        ConeBlock(label="cone", kind="soc", samples=odd, G=cone_g, h=np.abs(rng.normal(0.02, 0.005, (len(odd), 3)))),
        ConeBlock(
            label="box",
            kind="nonneg",
            samples=third,
            G=np.broadcast_to(box, (len(third), 6, d)),
            h=np.full((len(third), 6), 0.015),
        ),
    )
    return SampleConstraints.of(blocks, rng.normal(size=(n, d)) * 0.01)


def test_margins_reach_and_rotations_are_the_same_bits_in_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(11)
    n = 500
    cons = constraints(n, rng)
    p = cons.target + rng.normal(0, 0.01, (n, 3))
    tri = cons.target[None] + rng.normal(0, 0.01, (3, n, 3))
    picked = np.sort(rng.choice(n, 300, replace=False))
    direction = rng.normal(size=(2, len(picked), 3))
    qa, qb = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    qa /= np.linalg.norm(qa, axis=1, keepdims=True)
    qb /= np.linalg.norm(qb, axis=1, keepdims=True)
    f = rng.uniform(size=n)
    q_ref = np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])
    near = rng.normal(size=(n, 3))

    def compute() -> list[np.ndarray]:
        return [
            cons.margin(slice(0, n), p),
            cons.margin(np.arange(n), tri),
            cons.margin(picked, p[picked]),
            cons.margin(slice(3, n, 2), p[3::2]),
            cons.all_margins(p),
            cons.reach(picked, p[picked], direction, np.full(len(picked), 1e-3)),
            paths.slerp(qa, qb, f),
            paths.local_rpy_near(q_ref, qa, near),
        ]

    chunked(monkeypatch, WHOLE)
    whole = compute()
    chunked(monkeypatch, SMALL)
    parts = compute()
    assert np.isfinite(whole[0]).all() and (whole[0] < 0).any() and (whole[0] > 0).any()  # both sides of the rows
    assert np.isfinite(whole[5]).any()
    for a, b in zip(whole, parts, strict=True):
        assert a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("blend", [False, True])
def test_images_are_the_same_bits_in_chunks(monkeypatch: pytest.MonkeyPatch, blend: bool) -> None:
    rng = np.random.default_rng(5)
    n = 400
    pts = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    idx = np.array([0, 40, 41, 90, 200, 201, 333, n - 1])
    r = np.where(np.arange(len(idx)) % 7 == 0, 0.0, 0.004) if blend else None
    path = ProgramPath(model="blended-lines", points=pts[idx], index=idx, blend=r, u=np.linspace(0, 1, len(idx)))
    u = np.sort(rng.uniform(size=n))

    def compute() -> list[np.ndarray]:
        return [*paths.blended_images(path, pts), *paths.polyline_images(path, u)]

    chunked(monkeypatch, WHOLE)
    whole = compute()
    chunked(monkeypatch, SMALL)
    parts = compute()
    if blend:
        assert (whole[3] >= 0).any()  # some samples in a blend zone
    for a, b in zip(whole, parts, strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def oriented(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_oriented_csv(
        experiment1_demo(duration=6.0, rate=100.0, seed=2), tmp_path_factory.mktemp("chunks") / "demo.csv"
    )


@pytest.mark.parametrize(
    "program, options", [("rapid", {}), ("urscript", {}), ("urscript-servoj", {}), ("krl", {"motion": "spl"})]
)
def test_programs_are_the_same_bytes_in_chunks(
    monkeypatch: pytest.MonkeyPatch, oriented: Path, tmp_path: Path, program: str, options: dict
) -> None:
    """The whole program export (via points, blends, the certificate of the file as written) over 600 samples in
    chunks of 37 writes what it writes over whole arrays."""
    host = plugins.load()

    def written(size: int, out: Path) -> dict[str, bytes]:
        chunked(monkeypatch, size)
        opts = pipeline.JobOptions(exporters=(program,), export_options={program: options})
        pipeline.run(pipeline.Job(input=oriented, out=out, options=opts), host, progress=lambda _m: None)
        return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.name != "manifest.json"}

    whole, parts = written(WHOLE, tmp_path / "whole"), written(SMALL, tmp_path / "parts")
    assert whole and whole == parts
