"""Every registered solver backend on tiny problems with known answers, and its failures."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from emgpost.errors import SolverError, UsageError, VerificationError
from emgpost.jobs import pipeline
from emgpost.problem import native_solution, run_native
from emgpost.types import ConeSpec, ConicProblem, Solution, SolverCapabilities, Status

from ...conftest import EXAMPLE, host_with_plugin


def qp(rows: np.ndarray, rhs: np.ndarray, n: int = 2) -> ConicProblem:
    """min ½||x||² - ... subject to rows x <= rhs (non-negative slack)."""
    return ConicProblem(
        P=sp.csc_matrix(np.eye(n)),
        c=np.zeros(n),
        A=sp.csc_matrix(rows),
        b=rhs,
        cones=(ConeSpec(kind="nonneg", dim=len(rhs)),),
    )


def test_known_optimum(solver: object) -> None:
    # min ½||x||² s.t. x0 >= 1, x0 + x1 >= 3  ->  x = (1.5, 1.5)
    sol = solver.solve(qp(np.array([[-1.0, 0.0], [-1.0, -1.0]]), np.array([-1.0, -3.0])), x0=None, options={})
    assert sol.status is Status.SOLVED and sol.backend == solver.name
    np.testing.assert_allclose(sol.x, [1.5, 1.5], atol=1e-6)
    assert sol.iterations > 0 and sol.solve_time >= 0


def test_warm_start_flag(solver: object) -> None:
    sol = solver.solve(qp(np.array([[-1.0, 0.0]]), np.array([-1.0])), x0=np.array([2.0, 0.0]), options={})
    assert sol.status is Status.SOLVED and sol.warm_started is solver.capabilities.warm_start
    np.testing.assert_allclose(sol.x, [1.0, 0.0], atol=1e-6)


@pytest.mark.needs(second_order_cones=True)
def test_second_order_cone(solver: object) -> None:
    # min ½||x - (3, 4)||² s.t. ||x|| <= 1  ->  x = (0.6, 0.8); rows: s = (1, -x) in SOC
    a = sp.csc_matrix(np.vstack([np.zeros((1, 2)), np.eye(2)]))
    prob = ConicProblem(
        P=sp.csc_matrix(np.eye(2)),
        c=np.array([-3.0, -4.0]),
        A=a,
        b=np.array([1.0, 0.0, 0.0]),
        cones=(ConeSpec(kind="soc", dim=3),),
    )
    sol = solver.solve(prob, x0=None, options={})
    assert sol.status is Status.SOLVED
    np.testing.assert_allclose(sol.x, [0.6, 0.8], atol=1e-6)


def test_infeasible_is_reported(solver: object) -> None:
    sol = solver.solve(qp(np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([-1.0, -1.0])), x0=None, options={})
    assert sol.status in (Status.INFEASIBLE, Status.NUMERICAL, Status.MAX_ITER, Status.FAILED)
    assert sol.status is not Status.SOLVED and sol.x is None


def test_inconsistent_problem_never_reaches_native_code() -> None:
    # piqp and proxsuite abort the whole process on mismatched sizes, so the host refuses them
    with pytest.raises(ValueError, match="inconsistent sizes"):
        ConicProblem(
            P=sp.csc_matrix(np.eye(3)),
            c=np.zeros(3),
            A=sp.csc_matrix(np.ones((1, 2))),
            b=np.ones(1),
            cones=(ConeSpec(kind="nonneg", dim=1),),
        )


class _Liar:
    """Claims success with control points 5 cm off: verification must catch it."""

    name = "liar"
    capabilities = SolverCapabilities(cones=frozenset({"zero", "nonneg", "soc"}))

    def solve(self, problem: ConicProblem, *, x0: object, options: object) -> Solution:
        return Solution(
            x=np.full(problem.n_var, 5.0),
            status=Status.SOLVED,
            backend=self.name,
            status_text="Solved",
            iterations=1,
            solve_time=0.0,
        )


def test_a_wrong_solution_is_never_a_silent_success(tmp_path: Path) -> None:
    host = host_with_plugin("liar-plugin", "register_solvers", _Liar())
    job = pipeline.Job(
        input=EXAMPLE, out=tmp_path / "o", options=pipeline.JobOptions(constraints="ball", solver="liar", lam=1e-3)
    )
    with pytest.raises(VerificationError, match=r"leaves its tolerance: ball margin -"):
        pipeline.run(job, host, progress=lambda _m: None)
    assert not (tmp_path / "o").exists() and not list(tmp_path.iterdir())


def test_unknown_setting_is_a_usage_error(solver: object) -> None:
    with pytest.raises(UsageError, match=rf"{solver.name} has no setting 'no_such_setting'"):
        solver.solve(qp(np.array([[-1.0, 0.0]]), np.array([-1.0])), x0=None, options={"no_such_setting": 1})


def test_mapper_contract(mapper: object) -> None:
    """Monotone non-increasing, ρ(0) = ρ_max, ρ(1) = ρ_min, shape kept (DESIGN.md)."""
    sigma = np.linspace(0, 1, 1001)
    rho = mapper.map(sigma, 0.005, 0.025, {})
    assert rho.shape == sigma.shape and np.all(np.isfinite(rho))
    assert np.all(np.diff(rho) <= 1e-15)
    assert rho[0] == pytest.approx(0.025) and rho[-1] == pytest.approx(0.005)
    assert mapper.map(np.array([-0.5, 1.5]), 0.005, 0.025, {}).tolist() == pytest.approx([0.025, 0.005])


@pytest.mark.parametrize(
    ("package", "native"),
    [
        ("emgpost_clarabel", lambda: __import__("clarabel").SolverStatus),
        ("emgpost_piqp", lambda: __import__("piqp")),
        ("emgpost_proxsuite", lambda: __import__("proxsuite").proxqp.QPSolverOutput),
    ],
)
def test_status_tables_name_native_statuses(package: str, native: Callable[[], object]) -> None:
    # the tables map by name: a misspelt name would turn that status into FAILED without a word
    statuses, enum = importlib.import_module(package).STATUSES, native()
    names = [n for group in statuses.values() for n in group]
    assert names and not [n for n in names if not hasattr(enum, n)]
    assert len(names) == len(set(names)), "a native status listed under two of ours"


def test_native_solution_maps_by_name_and_keeps_x_only_when_usable() -> None:
    table = {Status.SOLVED: ("OK",), Status.INACCURATE: ("ALMOST",)}
    solved = native_solution("b", "Enum.OK", table, [1, 2], iterations=3, solve_time=0.5)
    assert (solved.status, solved.status_text, solved.backend, solved.iterations) == (Status.SOLVED, "OK", "b", 3)
    np.testing.assert_array_equal(solved.x, [1.0, 2.0])
    almost = native_solution("b", "ALMOST", table, [1, 2], iterations=3, solve_time=0.5)
    assert almost.status is Status.INACCURATE and almost.x is None  # usable is SOLVED only by default
    unknown = native_solution("b", "Enum.WHAT", table, [1, 2], iterations=0, solve_time=0.0)
    assert unknown.status is Status.FAILED and unknown.status_text == "WHAT" and unknown.x is None


def test_run_native_times_the_call_and_names_the_backend_on_failure() -> None:
    value, seconds = run_native("b", 7, lambda: 42)
    assert value == 42 and seconds >= 0

    class Panic(BaseException):  # what pyo3 raises on a Rust panic
        pass

    def panics() -> None:
        raise Panic("boom")

    with pytest.raises(SolverError, match=r"^b failed on a problem with 7 unknowns: Panic: boom$"):
        run_native("b", 7, panics)

    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_native("b", 7, interrupted)
