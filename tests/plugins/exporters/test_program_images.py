"""The blended-lines and interpolating images find each sample's segment once (each segment's number repeated
over its samples, each segment's length once) and give what a search and a norm per sample give."""

from __future__ import annotations

import numpy as np
import pytest

from emgpost.export import paths
from emgpost.export.paths import ProgramPath


def plain_images(path: ProgramPath, pts: np.ndarray) -> list[np.ndarray]:
    """blended_images as before: a search for every sample's segment, the length of its segment per sample."""
    n = len(pts)
    c = paths.segment_of(path.index, np.arange(n))
    f, foot = paths.feet(path.points[c], path.points[c + 1], pts)
    L = np.linalg.norm(path.points[c + 1] - path.points[c], axis=1)
    r = np.zeros(path.kept) if path.blend is None else np.asarray(path.blend)
    zone = np.full(n, -1, dtype=np.int64)
    start = (f * L <= r[c]) & (c >= 1) & (r[c] > 0)
    zone[start] = c[start]
    end = ((1.0 - f) * L <= r[c + 1]) & (c + 1 <= path.kept - 2) & (r[c + 1] > 0)
    zone[end] = c[end] + 1
    return [foot, f, c, zone]


@pytest.mark.parametrize(
    "index",
    [
        [0, 40, 41, 90, 200, 201, 333, 399],  # every sample from the first to the last: numbers repeated
        [0, 399],
        [0, 1, 2, 399],
        [3, 90, 200, 350],  # not from the first to the last sample: the search
        [0, 90, 90, 399],  # a repeated point: the search
    ],
)
def test_blended_images_are_those_of_a_search_per_sample(index: list[int]) -> None:
    rng = np.random.default_rng(len(index))
    n = 400
    pts = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    idx = np.array(index)
    blend = np.where((np.arange(len(idx)) == 0) | (np.arange(len(idx)) == len(idx) - 1), 0.0, 0.004)
    path = ProgramPath(model="blended-lines", points=pts[idx], index=idx, blend=blend)
    fast, plain = paths.blended_images(path, pts), plain_images(path, pts)
    assert len(idx) < 3 or (plain[3] >= 0).any()  # some samples in a blend zone
    for a, b in zip(fast, plain, strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_interpolating_images_segments_are_those_of_a_search_per_sample() -> None:
    rng = np.random.default_rng(3)
    n = 300
    pts = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    idx = np.array([0, 30, 75, 76, 150, 240, n - 1])
    path = ProgramPath(model="interpolating", points=pts[idx], index=idx, stops=np.isin(idx, [150]))
    _image, _frac, c = paths.interpolating_images(path, pts)
    assert c.tobytes() == paths.segment_of(idx, np.arange(n)).tobytes()
