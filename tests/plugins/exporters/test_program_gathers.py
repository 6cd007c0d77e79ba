"""The margins of gathered samples (read from the sample-major copy of the rows, each block on the samples it
constrains only) are the same bits as every block over every sample read from the sample-minor rows, and so are
the via points, blends and programs chosen with them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emgpost.export import margins
from emgpost.export.margins import SampleConstraints
from emgpost.jobs import pipeline, plugins
from emgpost.testing.synth import experiment1_demo

from .programs import write_oriented_csv
from .test_program_chunks import constraints


def plain_margin(self: SampleConstraints, j: np.ndarray | slice, p: np.ndarray) -> np.ndarray:
    """The margins as before: every block over every sample of ``j``, its rows gathered from (d, m, n) and (m, n)."""
    e = p - self.target[j]
    out = np.full(e.shape[:-1], np.inf)
    for r in self.rows:
        has = r.has[j]
        if not has.any():
            continue
        ht, gt = r.ht[:, j], r.gt if r.gt.shape[2] == 1 else r.gt[:, :, j]
        prod = [sum(gt[k, i] * e[..., k] for k in range(gt.shape[0])) for i in range(gt.shape[1])]
        s = [ht[i] - x for i, x in enumerate(prod)]
        if r.kind == "nonneg":
            mm = np.minimum.reduce(s) if len(s) > 1 else s[0]
        elif r.kind == "zero":
            mm = -np.maximum.reduce([np.abs(x) for x in s])
        else:
            mm = s[0] - np.sqrt(sum(x * x for x in s[1:]))
        out = np.minimum(out, mm) if has.all() else np.where(has, np.minimum(out, mm), out)
    return out


def test_margins_and_reaches_of_gathered_samples_are_the_same_bits() -> None:
    rng = np.random.default_rng(23)
    n = 600
    cons = constraints(n, rng)
    p = cons.target + rng.normal(0, 0.01, (n, 3))
    tri = cons.target[None] + rng.normal(0, 0.01, (3, n, 3))
    picked = np.sort(rng.choice(n, 250, replace=False))
    sixteenth = np.arange(5, n, 16)
    direction = rng.normal(size=(2, len(picked), 3))
    cases = [
        (slice(0, n), p),
        (slice(7, 300), p[7:300]),
        (np.arange(n), tri),
        (picked, p[picked]),
        (sixteenth, tri[:, sixteenth]),
        (np.arange(0, n, 3), p[::3]),  # the box's samples only: the other blocks constrain a part of them
    ]
    for j, q in cases:
        fast, plain = cons.margin(j, q), plain_margin(cons, j, q)
        assert fast.shape == plain.shape and fast.tobytes() == plain.tobytes()
        assert (plain < 0).any() and (plain > 0).any()  # both sides of the rows
    assert any(r.major for r in cons.rows)  # the gathers read the sample-major copy
    before = cons.reach(picked, p[picked], direction, np.full(len(picked), 1e-3))
    for r in cons.rows:
        r.major.clear()
    again = cons.reach(picked, p[picked], direction, np.full(len(picked), 1e-3))
    assert np.isfinite(before).any() and before.tobytes() == again.tobytes()


@pytest.fixture(scope="module")
def oriented(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_oriented_csv(
        experiment1_demo(duration=6.0, rate=100.0, seed=4), tmp_path_factory.mktemp("gathers") / "demo.csv"
    )


@pytest.mark.parametrize("program, options", [("rapid", {}), ("urscript", {}), ("krl", {"motion": "spl"})])
def test_programs_are_the_same_bytes_as_with_the_plain_margins(
    monkeypatch: pytest.MonkeyPatch, oriented: Path, tmp_path: Path, program: str, options: dict
) -> None:
    """Via points, blends, SPLINE blocks and the certificate of the file: what the plain margins choose and write."""
    host = plugins.load()

    def written(out: Path) -> dict[str, bytes]:
        opts = pipeline.JobOptions(exporters=(program,), export_options={program: options})
        pipeline.run(pipeline.Job(input=oriented, out=out, options=opts), host, progress=lambda _m: None)
        return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.name != "manifest.json"}

    fast = written(tmp_path / "fast")
    monkeypatch.setattr(margins.SampleConstraints, "_margin", plain_margin)
    plain = written(tmp_path / "plain")
    assert fast and fast == plain
