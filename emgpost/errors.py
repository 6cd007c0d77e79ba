"""The error vocabulary of emgpost.

Every error a user can cause or meet says what went wrong, where (file, line,
column, topic, plugin) and how to fix it. The CLI prints these without a
traceback; anything else reaching the CLI is a bug.
"""

from __future__ import annotations

from collections.abc import Iterable


class EmgpostError(Exception):
    """Base class of every error emgpost reports to a user.

    ``exit_code`` is what the CLI exits with: 2 for anything about the input and its options (the user can fix
    it: a bad value, an implausible unit, an infeasible fit, a refused exporter option), 1 for a failure of
    emgpost or the machine (a solver that crashes, a verification that fails, a disk that is full, a bug).
    docs/limits.md, "Exit status", states the rule.
    """

    exit_code = 1


class UsageError(EmgpostError):
    """A bad option value or combination (names the option and valid values)."""

    exit_code = 2


class ConfigError(UsageError):
    """A job or service configuration is invalid (names the key and the choices)."""


class InputError(UsageError):
    """A reader could not produce a demonstration (names the file, line or column)."""


class BackendNotFound(UsageError):
    """No plugin of that kind has that name (lists the registered names)."""


class PluginError(EmgpostError):
    """A plugin registered something invalid (names the plugin and the object)."""


class CapabilityError(UsageError):
    """The chosen solver cannot take the cones a constraint set emits."""


class InfeasibleError(EmgpostError):
    """No feasible trajectory was found (reports N tried and the worst residual, or where a time law cannot run).

    A property of the input and its options (a tolerance below the noise, a path with a cusp that a time law
    cannot run through, limits that allow no motion): exit 2, as every error the user can fix.
    """

    exit_code = 2


class InfeasibleFitError(InfeasibleError):
    """No N the search tried fits a problem (position, orientation, joints) within its tolerance.

    A property of the input and its options, not a failure: it names the problem, the file, the
    worst margin in the problem's unit and the option that loosens it (exit 2). ``tried`` holds the
    (N, worst margin) pairs of the search, ``n_max`` the largest N it could try.
    """

    exit_code = 2

    def __init__(self, message: str, *, tried: tuple[tuple[int, float], ...] = (), n_max: int = 0) -> None:
        super().__init__(message)
        self.tried = tried
        self.n_max = n_max


class SolverError(EmgpostError):
    """A solver backend failed (names the backend and its status)."""


class VerificationError(EmgpostError):
    """A solver result violates a tolerance beyond the backend's declared accuracy."""


class ExportError(EmgpostError):
    """An exporter could not write its output."""


class EmgpostWarning(UserWarning):
    """Something worth knowing that does not stop the job."""


def close_names(name: str, choices: Iterable[str], *, n: int = 1, cutoff: float = 0.6) -> list[str]:
    """The names a user most likely meant by ``name``: every message's "did you mean" comes from here.

    A choice that begins with what was typed comes first (``export`` → ``exporters``, which difflib alone would
    rank below ``report``), then difflib's nearest by similarity.
    """
    pool = list(dict.fromkeys(str(c) for c in choices))
    typed = str(name)
    first = [c for c in pool if len(typed) >= 3 and c != typed and c.startswith(typed)]
    import difflib

    near = [c for c in difflib.get_close_matches(typed, pool, n=n + len(first), cutoff=cutoff) if c not in first]
    return (sorted(first, key=len) + near)[:n]


def did_you_mean(name: str, choices: Iterable[str], *, n: int = 1, cutoff: float = 0.6) -> str:
    """`` (did you mean 'x'?)`` (or `` (did you mean 'x' or 'y'?)``) for ``name`` among ``choices``, or ``""``."""
    close = close_names(name, choices, n=n, cutoff=cutoff)
    return f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
