"""pytest plugin for emgpost plugin authors (registered as ``pytest11``).

Fixtures:

- ``emgpost_host``: the plugin host built from the installed entry points;
- ``reference_demo``: a small seeded synthetic demonstration (8 s, 100 Hz,
  3-D, stiffness high at welding points), as a ``Demonstration``;
- ``reference_demo_csv``: the same written as a CSV file in ``tmp_path``;
- ``reference_trajectory``: a verified ``Trajectory`` fitted to it.

Contract classes: subclass one in your plugin's test module and set the
object under test as a class attribute; every ``test_*`` method then checks
one promise of the contract in ``emgpost.contracts``::

    from emgpost.testing import ExporterContract
    from emgpost_fanuc import FanucExporter

    class TestFanuc(ExporterContract):
        exporter = FanucExporter()

The first-party plugins run the same classes in emgpost's own test suite.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from emgpost import contracts
from emgpost.errors import EmgpostError, InputError
from emgpost.types import (
    CONE_KINDS,
    ConeSpec,
    ConicProblem,
    Demonstration,
    Status,
    ToleranceProfile,
)


def _reference() -> Demonstration:
    from emgpost.testing.synth import experiment1_demo

    d = experiment1_demo(duration=8.0, rate=100.0, seed=5)
    return Demonstration(t=d.t, q=d.q, axes=("x", "y", "z"), sigma=d.sigma)


@pytest.fixture(scope="session")
def emgpost_host() -> Any:
    """The plugin host from the installed entry points (as the CLI builds it)."""
    from emgpost.run import plugins

    return plugins.load()


@pytest.fixture(scope="session")
def reference_demo() -> Demonstration:
    """8 s at 100 Hz of the synthetic experiment-1 demonstration (seed 5)."""
    return _reference()


@pytest.fixture
def reference_demo_csv(tmp_path: Path) -> Path:
    """``reference_demo`` as ``t,x,y,z,sigma`` CSV."""
    from emgpost.testing.synth import experiment1_demo, write_csv

    path = tmp_path / "reference.csv"
    write_csv(experiment1_demo(duration=8.0, rate=100.0, seed=5), path)
    return path


@pytest.fixture(scope="session")
def reference_trajectory(emgpost_host: Any, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A verified trajectory of the reference demonstration (box constraints, default solver)."""
    from emgpost.run import pipeline
    from emgpost.testing.synth import experiment1_demo, write_csv

    src = tmp_path_factory.mktemp("emgpost-ref") / "reference.csv"
    write_csv(experiment1_demo(duration=8.0, rate=100.0, seed=5), src)
    job = pipeline.Job(input=src, out=src.parent / "out", options=pipeline.JobOptions(constraints="box", exporters=()))
    return pipeline.run(job, emgpost_host, progress=lambda _m: None).trajectory


def _check_registered(obj: Any, kind: str) -> None:
    protocol, caps = contracts.KINDS[kind]
    assert isinstance(obj.name, str) and obj.name, "needs a non-empty name"
    assert isinstance(obj.capabilities, caps), f"capabilities must be a {caps.__name__}"
    assert isinstance(obj, protocol), f"does not implement {protocol.__name__}"


class ReaderContract:
    """Set ``reader`` and implement the ``sample_input`` fixture (a valid file of your format)."""

    reader: ClassVar[Any]

    @pytest.fixture
    def sample_input(self, tmp_path: Path) -> Path:  # pragma: no cover - the subclass provides it
        raise NotImplementedError("override the sample_input fixture with a path to a valid input")

    def test_declares_itself(self) -> None:
        _check_registered(self.reader, "reader")

    def test_reads_a_valid_demonstration(self, sample_input: Path) -> None:
        assert self.reader.can_read(sample_input)
        demo = self.reader.read(sample_input, {})
        assert isinstance(demo, Demonstration) and demo.n >= 4
        assert np.all(np.diff(demo.t) > 0) and np.all(np.isfinite(demo.q))
        assert demo.sigma is None or (demo.sigma.min() >= 0 and demo.sigma.max() <= 1)
        assert demo.q.flags.writeable is False

    def test_garbage_is_an_input_error(self, tmp_path: Path, sample_input: Path) -> None:
        bad = tmp_path / ("garbage" + sample_input.suffix)
        bad.write_bytes(b"\x00\xffnot a recording\n" * 3)
        with pytest.raises(EmgpostError) as info:
            self.reader.read(bad, {})
        assert str(bad.name) in str(info.value), "the error must name the file"

    def test_missing_file_is_an_input_error(self, tmp_path: Path, sample_input: Path) -> None:
        with pytest.raises(InputError):
            self.reader.read(tmp_path / ("missing" + sample_input.suffix), {})


class MapperContract:
    """Set ``mapper``; options default to ``{}`` (override ``options``)."""

    mapper: ClassVar[Any]
    options: ClassVar[dict[str, Any]] = {}

    def test_declares_itself(self) -> None:
        _check_registered(self.mapper, "mapper")

    def test_endpoints_and_monotone(self) -> None:
        sigma = np.linspace(0.0, 1.0, 2001)
        rho = np.asarray(self.mapper.map(sigma, 0.005, 0.025, dict(self.options)))
        assert rho.shape == sigma.shape and np.all(np.isfinite(rho))
        assert math.isclose(rho[0], 0.025, rel_tol=1e-9) and math.isclose(rho[-1], 0.005, rel_tol=1e-9)
        assert np.all(np.diff(rho) <= 1e-15), "a stiffer hand must never get a looser tolerance"

    def test_random_pairs_and_clipping(self) -> None:
        rng = np.random.default_rng(0)
        a, b = rng.uniform(0, 1, 5000), rng.uniform(0, 1, 5000)
        ra = np.asarray(self.mapper.map(np.minimum(a, b), 0.002, 0.03, dict(self.options)))
        rb = np.asarray(self.mapper.map(np.maximum(a, b), 0.002, 0.03, dict(self.options)))
        assert np.all(rb <= ra + 1e-15)
        out = np.asarray(self.mapper.map(np.array([-1.0, 2.0]), 0.002, 0.03, dict(self.options)))
        assert np.allclose(out, [0.03, 0.002])


class ConstraintSetContract:
    """Set ``constraint_set``; runs on ``reference_demo`` with a varying tolerance."""

    constraint_set: ClassVar[Any]

    def test_declares_itself(self) -> None:
        _check_registered(self.constraint_set, "constraint")
        assert self.constraint_set.capabilities.emits <= CONE_KINDS

    def test_rows_match_the_declaration(self, reference_demo: Demonstration) -> None:
        from emgpost.fit.search import sample_parameters

        demo = reference_demo
        rho = 0.025 - 0.02 * demo.sigma
        rows = self.constraint_set.rows(demo, sample_parameters(demo.t), ToleranceProfile(rho=rho), {})
        assert rows.cones <= self.constraint_set.capabilities.emits, "emitted cones not declared"
        covered = np.zeros(demo.n, bool)
        for blk in rows.blocks:
            assert blk.G.shape[2] == demo.dim
            assert np.all((blk.samples >= 1) & (blk.samples <= demo.n - 2)), "interior samples only"
            covered[blk.samples] = True
        assert covered[1:-1].all(), "every interior sample needs rows"
        zero = np.zeros((demo.n, demo.dim))
        for blk in rows.blocks:  # the demonstration itself (e = 0) is strictly inside
            assert np.all(blk.margin(zero) > 0)
        far = np.full((demo.n, demo.dim), 0.1)  # 10 cm off everywhere is outside
        assert min(float(b.margin(far).min()) for b in rows.blocks if len(b.samples)) < 0

    def test_straight_line_bound_holds(self, reference_demo: Demonstration) -> None:
        """Optional ``straight_line_bound``: an error longer than the stated bound is outside the rows."""
        from emgpost.bounds import ToleranceBound
        from emgpost.fit.search import sample_parameters

        method = getattr(self.constraint_set, "straight_line_bound", None)
        if not callable(method):
            pytest.skip("the constraint set states no straight-line bound (optional)")
        demo = reference_demo
        tol = ToleranceProfile(rho=0.025 - 0.02 * demo.sigma)
        bound = method(tol, demo.dim, {})
        assert isinstance(bound, ToleranceBound) and bound.description
        if bound.bound is None:
            return
        assert bound.bound.shape == tol.rho.shape
        rows = self.constraint_set.rows(demo, sample_parameters(demo.t), tol, {})
        rng = np.random.default_rng(7)
        for _ in range(8):
            v = rng.normal(size=(demo.n, demo.dim))
            e = v / np.linalg.norm(v, axis=1)[:, None] * bound.bound[:, None] * (1 + 1e-6)
            worst = np.full(demo.n, np.inf)
            for blk in rows.blocks:
                if len(blk.samples):
                    np.minimum.at(worst, blk.samples, blk.margin(e))
            assert np.all(worst[1:-1] < 0), "a point beyond the stated straight-line bound meets the rows"


class SolverContract:
    """Set ``solver``; checks known optima, the declared cones and the failure statuses."""

    solver: ClassVar[Any]

    def _qp(self) -> ConicProblem:
        import scipy.sparse as sp

        return ConicProblem(P=sp.csc_matrix(np.eye(2)), c=np.zeros(2), A=sp.csc_matrix([[-1.0, 0.0], [-1.0, -1.0]]),
                            b=np.array([-1.0, -3.0]), cones=(ConeSpec(kind="nonneg", dim=2),))

    def test_declares_itself(self) -> None:
        _check_registered(self.solver, "solver")
        assert "nonneg" in self.solver.capabilities.cones

    def test_known_qp_optimum(self) -> None:
        sol = self.solver.solve(self._qp(), x0=None, options={})
        assert sol.status is Status.SOLVED and sol.backend == self.solver.name
        assert np.allclose(sol.x, [1.5, 1.5], atol=1e-6)

    def test_second_order_cone_if_declared(self) -> None:
        if "soc" not in self.solver.capabilities.cones:
            pytest.skip(f"{self.solver.name}: no second-order cones declared")
        import scipy.sparse as sp

        prob = ConicProblem(P=sp.csc_matrix(np.eye(2)), c=np.array([-3.0, -4.0]),
                            A=sp.csc_matrix(np.vstack([np.zeros((1, 2)), np.eye(2)])), b=np.array([1.0, 0.0, 0.0]),
                            cones=(ConeSpec(kind="soc", dim=3),))
        sol = self.solver.solve(prob, x0=None, options={})
        assert sol.status is Status.SOLVED and np.allclose(sol.x, [0.6, 0.8], atol=1e-6)

    def test_infeasible_is_not_solved(self) -> None:
        import scipy.sparse as sp

        prob = ConicProblem(P=sp.csc_matrix(np.eye(2)), c=np.zeros(2), A=sp.csc_matrix([[-1.0, 0.0], [1.0, 0.0]]),
                            b=np.array([-1.0, -1.0]), cones=(ConeSpec(kind="nonneg", dim=2),))
        sol = self.solver.solve(prob, x0=None, options={})
        assert sol.status is not Status.SOLVED and sol.x is None

    def test_warm_start_flag_matches_capabilities(self) -> None:
        sol = self.solver.solve(self._qp(), x0=np.array([2.0, 2.0]), options={})
        assert sol.warm_started is self.solver.capabilities.warm_start


class ExporterContract:
    """Set ``exporter``; exports ``reference_trajectory`` into ``tmp_path``."""

    exporter: ClassVar[Any]
    options: ClassVar[dict[str, Any]] = {}

    def test_declares_itself(self) -> None:
        _check_registered(self.exporter, "exporter")

    def test_writes_whole_files_it_declares(self, reference_trajectory: Any, tmp_path: Path) -> None:
        if reference_trajectory.kind not in self.exporter.capabilities.kinds:
            pytest.skip(f"{self.exporter.name} takes {self.exporter.capabilities.kinds}")
        paths = [Path(p) for p in self.exporter.export(reference_trajectory, tmp_path, dict(self.options))]
        assert paths, "an exporter returns the paths it wrote"
        for p in paths:
            assert p.exists() and tmp_path in p.parents and p.stat().st_size > 0
        leftovers = [p.name for p in tmp_path.rglob("*") if p.name.endswith(".part") or p.name.startswith(".")]
        assert not leftovers, f"temporary files left behind: {leftovers}"
