"""The plugin contract: every hook emgpost calls, with when and how.

Plugins implement these with ``@emgpost.hookimpl`` in a module named by an
entry point in the ``emgpost`` group. Registration hooks get a ``register``
callback and call it once per object; the host validates each object against
``emgpost.contracts`` and reports the plugin at fault. Decision hooks are
``firstresult``: the first non-None answer wins, and the host's own defaults
are ``trylast`` so any installed plugin can override them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pluggy

if TYPE_CHECKING:
    import click

    from emgpost.contracts import ConstraintSet, Exporter, Reader, RobotModel, SolverBackend, StiffnessMapper
    from emgpost.job import Job, JobResult

hookspec = pluggy.HookspecMarker("emgpost")
hookimpl = pluggy.HookimplMarker("emgpost")

# ----------------------------------------------------------------- registration


@hookspec
def register_readers(register: Callable[[Reader], None]) -> None:
    """Register input readers: call ``register(reader)`` for each.

    Called once, when the host first reads its registry (a job, ``plugins``,
    ``backends``; not ``--help``). Each reader has a unique
    ``name``, ``capabilities: ReaderCapabilities``, ``can_read(path)`` and
    ``read(path, options) -> Demonstration``.
    """


@hookspec
def register_stiffness_mappers(register: Callable[[StiffnessMapper], None]) -> None:
    """Register σ → ρ mappers: call ``register(mapper)`` for each.

    Every mapper must be monotone non-increasing in σ with ρ(0) = ρ_max and
    ρ(1) = ρ_min; the test suite checks this for every registered mapper.
    The host calls ``map(sigma, rho_min, rho_max, options)``, adding
    ``t=`` (the sample times in seconds, the clock σ is on) when the
    mapper's ``map`` accepts a keyword ``t``. It looks once, when the
    mapper is registered (``emgpost.contracts.takes_times``), so a mapper
    that does not declare ``t`` keeps working unchanged.
    """


@hookspec
def register_constraint_sets(register: Callable[[ConstraintSet], None]) -> None:
    """Register constraint sets: call ``register(constraint_set)`` for each.

    ``capabilities.emits`` lists the cone kinds its ``rows`` may contain;
    the host checks a solver can take them: natively, second-order cones as
    tangent-plane cuts on a QP-only solver, or as inscribed polytopes with
    ``--cones inscribed`` (``emgpost.problem.plan_cones`` decides).
    Rows that are the same for every sample (a box's ±I, a ball's) are best
    given as ``np.broadcast_to`` of one (m, d) matrix: a read-only array is
    kept as given, not copied per sample, and is evaluated as one product.
    """


@hookspec
def register_solvers(register: Callable[[SolverBackend], None]) -> None:
    """Register solver backends: call ``register(solver)`` for each.

    ``capabilities.cones`` says which cones it takes natively; a QP-only
    backend gets second-order cones as tangent-plane cuts, or as inscribed
    polytopes with ``--cones inscribed`` (``emgpost.problem.plan_cones``).
    """


@hookspec
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register exporters: call ``register(exporter)`` for each."""


@hookspec
def register_robots(register: Callable[[RobotModel], None]) -> None:
    """Register robot models: call ``register(model)`` for each.

    Each has a unique ``name``, ``capabilities: RobotCapabilities`` and
    ``describe() -> RobotDescription`` (its URDF, tool and base frames,
    published accelerations, home), called only when a job names it.
    """


@hookspec
def register_commands(cli: click.Group) -> None:
    """Add click commands to the ``emgpost`` CLI group.

    Called when the CLI starts, unless the command line names a built-in
    command (``emgpost run --help`` loads no plugin). A plugin of emgpost's
    own distribution that implements it is listed in
    ``emgpost.jobs.plugins.FIRST_PARTY_COMMANDS``.
    """


# ----------------------------------------------------------------- decisions


@hookspec(firstresult=True)
def select_reader(path: Path, readers: Mapping[str, Reader], options: Mapping[str, Any]) -> Reader | None:
    """Pick the reader for ``path`` when none was named. Stops at the first non-None result.

    The host's default (trylast) takes the first reader, by name, whose
    ``can_read(path)`` is true.
    """


@hookspec(firstresult=True)
def select_solver(
    cones: frozenset[str], solvers: Mapping[str, SolverBackend], options: Mapping[str, Any]
) -> SolverBackend | None:
    """Pick the solver for a problem with these cone kinds when none was named.

    Stops at the first non-None result. The host's default (trylast) prefers a
    backend that takes every cone natively, then a QP-only backend for which
    ``emgpost.problem.plan_cones`` finds a way (tangent-plane cuts, or
    inscribed polytopes unless ``options["exact"]``); ties go by preference,
    then name.
    """


# ----------------------------------------------------------------- lifecycle


@hookspec
def job_started(job: Job) -> None:
    """A job is about to read its input. Exceptions here are logged, not fatal."""


@hookspec
def job_finished(job: Job, result: JobResult) -> None:
    """A job wrote its verified outputs and manifest."""


@hookspec
def job_failed(job: Job, error: BaseException) -> None:
    """A job stopped with ``error``; nothing was written to its output directory."""
