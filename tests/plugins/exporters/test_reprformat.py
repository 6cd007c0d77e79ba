"""The numpy repr of poses-json (emgpost.export.reprformat) writes exactly what Python's repr and json.dumps write:
on millions of random doubles of every scale and bit pattern, hypothesis floats and the hard cases (powers of two
and ten and their neighbours, short decimals, 16-digit ties, subnormals, NaN, the infinities)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emgpost.export import reprformat


def _json(values: np.ndarray) -> list[str]:
    return [json.dumps(v) for v in values.tolist()]


def _check(values: np.ndarray) -> None:
    got, want = reprformat.reprs(values), _json(values)
    bad = [(v, g, w) for v, g, w in zip(values.tolist(), got, want, strict=True) if g != w]
    assert not bad, f"{len(bad)} of {values.size} differ, e.g. {bad[:5]}"


def _hard_values() -> np.ndarray:
    rng = np.random.default_rng(7)
    p10 = np.array([float(f"1e{k}") for k in range(-40, 40)])
    p2 = np.ldexp(1.0, np.arange(-1074, 1024))
    short = np.concatenate([np.arange(-3000, 3000) / 1000, np.arange(1, 2000) * 0.001, np.arange(1, 2000) / 64])
    digits = rng.integers(1, 10**15, 4000).astype(np.float64) * 10.0 ** rng.integers(-30, 3, 4000)
    # 16-digit decimals ending in 5: the 17-digit and 16-digit roundings are near ties
    fives = (rng.integers(10**14, 10**15, 4000) * 10 + 5).astype(np.float64) * 10.0 ** rng.integers(-25, 1, 4000)
    special = [
        0.0,
        -0.0,
        np.nan,
        -np.nan,
        np.inf,
        -np.inf,
        5e-324,
        -5e-324,
        2.2250738585072014e-308,
        1.7976931348623157e308,
    ]
    special += [0.1, 0.2, 0.3, 1 / 3, 2 / 3, 1e16, 1.5e16, 9007199254740993.0, 1e22, 1e23, 1e-5, 1e-4, 0.001, 2.0, 1.0]
    special += [9.999999999999999e15, 9999999999999998.0, 0.9999999999999999, 1.0000000000000002, 123456789012345678.0]
    base = np.concatenate([p10, p2, short, digits, fives, special])
    with np.errstate(over="ignore"):  # the largest float's neighbour is inf
        return np.concatenate([base, -base, np.nextafter(base, np.inf), np.nextafter(base, -np.inf)])


def test_hard_cases() -> None:
    _check(_hard_values())


@pytest.mark.parametrize("scale", [1e-28, 1e-20, 1e-9, 1e-4, 1e-3, 0.1, 1.0, 60.0, 1e4, 1e9, 1e15, 1e16, 9e16])
def test_random_doubles_of_each_scale(scale: float) -> None:
    rng = np.random.default_rng(int(np.log10(scale) * 100) % 2**32)
    _check(rng.standard_normal(80_000) * scale)
    _check(rng.uniform(0.5, 10.0, 30_000) * scale)


def test_random_bit_patterns() -> None:
    rng = np.random.default_rng(11)
    bits = rng.integers(-(2**63), 2**63, 100_000, dtype=np.int64, endpoint=False)
    _check(bits.view(np.float64))  # nine in ten beyond 1e17 or below 1e-28: Python's
    # exponents of 1e-28 to 1e17, where the numpy path works, and every significand
    exp = rng.integers(1023 - 93, 1023 + 57, 500_000, dtype=np.int64) << 52
    _check((exp | rng.integers(0, 2**52, 500_000, dtype=np.int64)).view(np.float64))


def test_the_numpy_path_does_the_work() -> None:
    # what Python formats itself is the rare case (the other tests would pass with everything left to it): ties and
    # near-ties, which a float64 of few fraction bits at 1e13 up meets often, and the ends of the range
    rng = np.random.default_rng(3)
    x = rng.standard_normal(200_000) * 10.0 ** rng.integers(-26, 12, 200_000)
    assert reprformat.python_share(np.concatenate([x, np.arange(60_000) / 1000])) < 1e-3
    assert reprformat.python_share(np.array([0.0, -0.0, 1.5, -2.25, 1e-5, 1e16, 0.1])) == 0.0
    assert reprformat.python_share(np.array([np.nan, np.inf, 5e-324, 1e300, 1e17, 2.0**-60])) == 1.0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True), min_size=1, max_size=60))
def test_hypothesis_floats(values: list[float]) -> None:
    _check(np.array(values, dtype=np.float64))


@pytest.mark.parametrize("shape", [(1,), (7,), (1, 1), (5, 3), (4, 4), (3, 1), (1, 6), (0,), (0, 3), (2, 0)])
def test_dumps_is_json_dumps_of_the_nested_list(shape: tuple[int, ...], monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(sum(shape) + len(shape))
    a = rng.standard_normal(shape) * 10.0 ** rng.integers(-8, 8, shape)
    if a.size:
        a.flat[0] = 0.0
        a.flat[-1] = np.nan if a.size > 2 else -0.0
    assert reprformat.dumps(a) == json.dumps(a.tolist()).encode()
    monkeypatch.setattr(reprformat, "BLOCK", 4)  # blocks of rows joined: the same text
    assert reprformat.dumps(a) == json.dumps(a.tolist()).encode()


def test_dumps_of_other_arrays() -> None:
    f32 = np.linspace(0, 1, 50, dtype=np.float32)  # tolist gives the float32 values as Python floats
    assert reprformat.dumps(f32) == json.dumps(f32.tolist()).encode()
    ints = np.arange(6).reshape(2, 3)
    assert reprformat.dumps(ints) == json.dumps(ints.tolist()).encode()
    big = np.random.default_rng(1).standard_normal((70_001, 3))  # several blocks
    assert reprformat.dumps(big) == json.dumps(big.tolist()).encode()
