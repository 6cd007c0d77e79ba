"""Time laws meet their limits at every output sample, with no allowance (emgpost.engine.timelaw).

Real pipeline, real TOPP-RA, no mocks. Every check reads samples.csv written
at 1 kHz by ``emgpost run ... --rate 1000``: once from its own velocity and
acceleration columns, once by finite differences of its positions (a central
second difference is a weighted mean of the acceleration over two samples,
so it can never exceed the true peak). The only slack is the rounding of
samples.csv's 12 significant digits, bounded explicitly.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from emgpost.app import cli
from emgpost.engine import timelaw
from emgpost.errors import UsageError

from ..conftest import EXAMPLE

RATE = 1000.0


def stop_and_go_demo(
    duration: float = 60.0, rate: float = 25.0, hold: float = 1.0, seed: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, sigma, hold_starts): a hand that runs a winding route and stops five times for ``hold`` s.

    Three stops are at the bottom of a 4 cm descent the hand then climbs back
    out of (the path turns back there: a near-cusp), two at corners of the
    route. Between stops: minimum-jerk legs, the level ones winding with 3 cm
    half-waves; 0.05 mm measurement noise; σ = 0.8 moving, 1 around the stops
    (so the fit keeps the stops: ρ is near ρ_min).
    """
    rng = np.random.default_rng(seed)
    c = np.array([0.5, 0.0, 0.3])
    top = c + np.array(
        [[-0.15, -0.10, 0], [-0.05, 0.08, 0], [0.08, 0.06, 0], [0.12, -0.08, 0], [-0.02, -0.12, 0], [-0.14, 0.02, 0]]
    )
    down = np.array([0.0, 0.0, -0.04])
    legs = [
        (top[1], False),
        (top[1] + down, True),
        (top[1], False),
        (top[2], True),
        (top[3], False),
        (top[3] + down, True),
        (top[3], False),
        (top[4], True),
        (top[4] + down, True),
        (top[4], False),
        (top[5], False),
    ]
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    starts = [top[0]] + [p for p, _ in legs[:-1]]
    lengths = np.array([np.linalg.norm(p - a) for (p, _), a in zip(legs, starts, strict=True)])
    durs = (duration - 1.0 - 5 * hold) * np.sqrt(lengths) / np.sqrt(lengths).sum()  # short legs slower
    q = np.tile(top[0], (n, 1))
    sigma = np.full(n, 0.8)
    t0, holds = 0.5, []
    for (p, stop), a, dur in zip(legs, starts, durs, strict=True):
        tau = np.clip((t - t0) / dur, 0.0, 1.0)
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sel = t >= t0
        d = p - a
        side = np.cross(d, [0.0, 0.0, 1.0])
        wind = np.zeros_like(s)
        if np.linalg.norm(side) > 1e-9 and not stop:
            side *= 0.03 / np.linalg.norm(side)
            wind = np.sin(np.pi * max(2, int(np.linalg.norm(d) / 0.03)) * s)
        q[sel] = a + s[sel, None] * d + wind[sel, None] * side
        t0 += dur
        if stop:
            holds.append(t0)
            sigma[(t >= t0 - 0.3) & (t < t0 + hold + 0.2)] = 1.0
            t0 += hold
    assert len(holds) == 5
    return t, q + rng.normal(scale=5e-5, size=q.shape), sigma, np.array(holds)


def write_demo(path: Path) -> Path:
    t, q, sigma, _ = stop_and_go_demo()
    rows = "".join(f"{a:.4f},{x:.6f},{y:.6f},{z:.6f},{s:.3f}\n" for a, (x, y, z), s in zip(t, q, sigma, strict=True))
    path.write_text("t,x,y,z,sigma\n" + rows)
    return path


@pytest.fixture(scope="module")
def stops_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_demo(tmp_path_factory.mktemp("stops") / "five_stops.csv")


def run_cli(src: Path, out: Path, *args: str) -> tuple[dict, dict[str, np.ndarray]]:
    assert cli.main(["run", str(src), "--out", str(out), "--rate", f"{RATE:g}", *args]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    lines = (out / "samples.csv").read_text().splitlines()
    assert json.loads((out / "samples.meta.json").read_text())["rate_hz"] == RATE
    cols = lines[0].split(",")
    table = np.loadtxt(lines[1:], delimiter=",")
    return manifest, {c: table[:, k] for k, c in enumerate(cols)}


def rounding(x: np.ndarray) -> np.ndarray:
    """Largest error of %.12g on each value (half a unit in the 12th significant digit)."""
    mag = np.floor(np.log10(np.maximum(np.abs(x), 1e-300)))
    return 0.5 * 10.0 ** (mag - 11)


def kinematics(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Columns and finite differences of samples.csv, with the CSV's rounding bound for each."""
    t = cols["t"]
    k = np.arange(len(t))
    nominal = t[0] + k / RATE  # the samples are t0 + k/rate, the last one t1 (trajectory.times)
    assert np.all(np.abs(t[:-1] - nominal[:-1]) <= 1e-7) and t[-1] - t[-2] <= 1 / RATE + 1e-9
    p = np.column_stack([cols[a] for a in ("x", "y", "z")])[:-1]  # uniform spacing: leave off t1
    h = 1.0 / RATE
    e = rounding(p)
    return {
        "v": np.column_stack([cols[f"v{a}"] for a in "xyz"]),
        "a": np.column_stack([cols[f"a{a}"] for a in "xyz"]),
        "v_fd": np.diff(p, axis=0) / h,
        "v_fd_err": (e[1:] + e[:-1]) / h,
        "a_fd": (p[2:] - 2 * p[1:-1] + p[:-2]) / h**2,
        "a_fd_err": (e[2:] + 2 * e[1:-1] + e[:-2]) / h**2,
    }


def assert_constant_speed_limits(m: dict, cols: dict[str, np.ndarray], speed: float, accel: float) -> dict:
    law = m["time_law"]
    assert law["name"] == "constant-speed" and law["accel"] == accel and law["speed"] == speed
    assert 0 < law["worst_limit_ratio"] <= 1 and law["accel_ratio"] <= 1 and law["speed_ratio"] <= 1
    k = kinematics(cols)
    a = k["a"]
    # the columns: ‖a‖ <= accel and speed <= --speed (the CSV rounds each value by 5e-12 relative)
    assert np.all(np.linalg.norm(a, axis=1) <= accel + np.linalg.norm(rounding(a), axis=1))
    assert np.all(np.linalg.norm(k["v"], axis=1) <= speed + np.linalg.norm(rounding(k["v"]), axis=1))
    # finite differences of the positions: the same bounds, tangential and centripetal together
    assert np.all(np.linalg.norm(k["a_fd"], axis=1) <= accel + np.linalg.norm(k["a_fd_err"], axis=1))
    assert np.all(np.linalg.norm(k["v_fd"], axis=1) <= speed + np.linalg.norm(k["v_fd_err"], axis=1))
    # and the columns are the positions' derivatives (so the bound is on the motion, not on a label)
    # (away from the 1 ms where the tangential acceleration switches or the path turns sharply)
    dev = np.linalg.norm(k["a_fd"] - a[1 : len(k["a_fd"]) + 1], axis=1)
    assert np.percentile(dev, 99) < 0.02 * accel
    return law


def assert_time_optimal_limits(m: dict, cols: dict[str, np.ndarray], vmax: float, amax: float) -> dict:
    law = m["time_law"]
    assert law["name"] == "time-optimal" and law["parameter"] == "arc length"
    assert 0.98 < law["worst_limit_ratio"] <= 1  # a limit is reached: time-optimal, not just slow
    assert law["velocity_ratio"] <= 1 and law["acceleration_ratio"] <= 1
    k = kinematics(cols)
    assert np.all(np.abs(k["v"]) <= vmax) and np.all(np.abs(k["a"]) <= amax)  # every axis, every sample
    assert np.all(np.abs(k["v_fd"]) <= vmax + k["v_fd_err"])
    assert np.all(np.abs(k["a_fd"]) <= amax + k["a_fd_err"])
    return law


def test_constant_speed_bounds_the_whole_acceleration_on_the_example(tmp_path: Path) -> None:
    m, cols = run_cli(EXAMPLE, tmp_path / "o", "--time-law", "constant-speed", "--speed", "0.1", "--accel", "0.5")
    law = assert_constant_speed_limits(m, cols, 0.1, 0.5)
    # it cruises where the path is straight and slows down where it curves (the near-cusps of the welds)
    # (peak_speed is measured on the law's table, which passes the plan's V between its nodes by ~1e-6)
    assert 0.1 * (1 - 1e-5) <= law["peak_speed"] <= 0.1 and law["slowdowns"]
    assert min(s["speed"] for s in law["slowdowns"]) < 0.01 and max(s["curvature"] for s in law["slowdowns"]) > 1e4
    speed = np.linalg.norm(np.column_stack([cols[f"v{a}"] for a in "xyz"]), axis=1)
    assert np.mean(np.abs(speed / 0.1 - 1) < 1e-3) > 0.5


def test_time_optimal_meets_every_axis_limit_on_the_example(tmp_path: Path) -> None:
    m, cols = run_cli(EXAMPLE, tmp_path / "o", "--time-law", "time-optimal", "--vmax", "0.25", "--amax", "1")
    law = assert_time_optimal_limits(m, cols, 0.25, 1.0)
    assert law["duration_s"] < 0.5 * 19.99  # much faster than the 20 s demonstration


def test_the_generated_demo_stops_five_times() -> None:
    t, q, _sigma, holds = stop_and_go_demo()
    assert t[-1] == 60.0 and len(t) == 1501 and np.allclose(np.diff(t), 0.04)
    for h in holds:
        still = q[(t > h + 0.05) & (t < h + 0.95)]
        assert len(still) >= 22 and np.ptp(still, axis=0).max() < 1e-3  # put for ~1 s (noise only)
    assert np.all(np.diff(holds) > 2)


@pytest.mark.parametrize("law", ["constant-speed", "time-optimal"])
def test_limits_hold_on_a_25hz_demo_that_stops_five_times(stops_csv: Path, tmp_path: Path, law: str) -> None:
    m, cols = run_cli(stops_csv, tmp_path / "o", "--time-law", law)  # the default limits
    assert m["verification"]["passed"]
    if law == "constant-speed":
        info = assert_constant_speed_limits(m, cols, 0.1, 0.5)
        assert info["slowdowns"] and info["speed_limited_fraction"] > 0
    else:
        assert_time_optimal_limits(m, cols, 0.25, 1.0)


@pytest.mark.parametrize("value", ["0", "-0.5", "nan"])
@pytest.mark.parametrize("option", ["--speed", "--accel", "--vmax", "--amax"])
def test_bad_limits_are_usage_errors(
    option: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spline = type("S", (), {"coef": np.zeros((5, 3))})()  # validation comes before any use of the path
    kw = {"--speed": (0.1, 0.5), "--accel": (0.1, 0.5), "--vmax": (0.25, 1.0), "--amax": (0.25, 1.0)}[option]
    args = list(kw)
    args[0 if option in ("--speed", "--vmax") else 1] = float(value)
    fn = timelaw.constant_speed if option in ("--speed", "--accel") else timelaw.time_optimal
    with pytest.raises(UsageError, match=option):
        fn(spline, *args)  # type: ignore[arg-type]
    if value == "0":  # and the CLI says so with exit status 2
        law = "constant-speed" if option in ("--speed", "--accel") else "time-optimal"
        assert (
            cli.main(["run", str(EXAMPLE), "--out", str(tmp_path / "o"), "--time-law", law, f"{option}={value}"]) == 2
        )
        assert option in capsys.readouterr().err


def test_a_speed_the_path_cannot_reach(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A cruise speed the path never reaches within --accel is refused (exit 2, no output), with the speed it allows."""
    code = cli.main(
        [
            "run",
            str(EXAMPLE),
            "--out",
            str(tmp_path / "o"),
            "-q",
            "--time-law",
            "constant-speed",
            "--speed",
            "50",
            "--accel",
            "0.5",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and not (tmp_path / "o").exists()
    assert "--speed 50 is never reached on this path within --accel 0.5" in err and "lower --speed to at most" in err
    allowed = float(re.search(r"lower --speed to at most ([\d.]+)", err).group(1))
    m, cols = run_cli(
        EXAMPLE, tmp_path / "p", "--time-law", "constant-speed", "--speed", f"{allowed:g}", "--accel", "0.5"
    )
    law = assert_constant_speed_limits(m, cols, allowed, 0.5)
    assert law["accel_ratio"] > 0.97  # at that speed it is the acceleration that limits


@pytest.mark.parametrize("name", ["constant-speed", "time-optimal"])
def test_every_law_is_a_c1_table_the_file_and_the_fmu_embed(tmp_path: Path, name: str) -> None:
    """The law IS its table (no second, exact function beside it): what samples.csv, the FMU and
    trajectory.json's time_mapping evaluate, continuous in u and u̇."""
    from emgpost.jobs import pipeline, plugins

    res = pipeline.run(
        pipeline.Job(
            input=EXAMPLE,
            out=tmp_path / "o",
            options=pipeline.JobOptions(time_law=name, exporters=("spline-json",)),
        ),
        plugins.load(environ={}),
        progress=lambda _m: None,
    )
    law = res.trajectory.time_law
    assert not hasattr(law, "exact") and law.name == name
    assert np.all(np.diff(law.t) > 0) and np.all(np.diff(law.u) > 0) and np.all(law.ud >= 0)
    assert law.u[0] == 0 and law.u[-1] == 1 and law.ud[0] == 0 and law.ud[-1] == 0
    # constant ü per interval is consistent with the table: u̇ and u integrate exactly
    dt = np.diff(law.t)
    np.testing.assert_allclose(law.ud[:-1] + law.udd * dt, law.ud[1:], atol=1e-9 * law.ud.max())
    np.testing.assert_allclose(law.u[:-1] + law.ud[:-1] * dt + 0.5 * law.udd * dt**2, law.u[1:], atol=1e-12)
    tm = json.loads((tmp_path / "o" / "trajectory.json").read_text())["time_mapping"]
    assert tm["kind"] == "piecewise-quadratic" and tm["t"] == law.t.tolist() and tm["udd"] == law.udd.tolist()


def test_a_table_that_does_not_join_is_refused() -> None:
    from emgpost.trajectory import TimeLaw

    t, u, ud = np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.5, 1.0]), np.full(3, 0.5)
    TimeLaw(name="ok", t=t, u=u, ud=ud, udd=np.zeros(2))
    with pytest.raises(ValueError, match=r"not a C1 table at row 0 \(t = 0 s\).*jump 0.05 in u"):
        TimeLaw(name="bad", t=t, u=u, ud=ud, udd=np.array([0.1, 0.0]))  # u̇ would not reach the next row's
    with pytest.raises(ValueError, match="udd m - 1"):
        TimeLaw(name="short", t=t, u=u, ud=ud, udd=np.zeros(3))


@pytest.mark.parametrize("law", ["constant-speed", "time-optimal"])
def test_an_exact_cusp_is_a_clear_error_naming_the_place(law: str) -> None:
    from emgpost.errors import InfeasibleError
    from emgpost.spline import BSpline, clamped_uniform_knots

    # a triple control point: s' = 0 at u = 0.5 and the path turns straight back (non-generic for a fit)
    pts = np.array([[0, 0, 0], [0.05, 0.01, 0], [0.1, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.05, -0.01, 0], [0, 0.02, 0]])
    spline = BSpline(knots=clamped_uniform_knots(len(pts)), coef=pts.astype(float))
    fn = timelaw.constant_speed if law == "constant-speed" else timelaw.time_optimal
    args = (0.1, 0.5) if law == "constant-speed" else (0.25, 1.0)
    with pytest.raises(
        InfeasibleError,
        match=rf"{law}: the path has a cusp at arc length 0.1009 .*u = 0.5000, demonstration t = 5.00 s",
    ):
        fn(spline, *args, demo_time=(0.0, 10.0))
