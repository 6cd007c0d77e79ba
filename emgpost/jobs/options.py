"""Every check of a job's options: the bounds generated from the ``JobOptions`` fields, the cross-field rules,
the plugin names and exporter options, the output folder (all before the read), and what depends on the input
(sizes, the exporters' demonstration kinds) right after it.

A value outside its bounds is a usage error (exit 2) naming the option, before anything is read or
allocated; the sizes that depend on the input (sampled exports, inscribed polytopes) are estimated once
the input is read and refused above the limit of :func:`emgpost.limits.memory_limit` (shared with the
readers' pre-read estimates). $EMGPOST_MEMORY_LIMIT_GB raises or lowers the limit. docs/limits.md lists the
bounds; they are the ``Opt`` bounds of emgpost/job.py.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost import atomic
from emgpost import options as face
from emgpost.errors import PluginError, UsageError, did_you_mean
from emgpost.job import RULES, Job, JobOptions
from emgpost.limits import memory_limit  # the limit readers share
from emgpost.robots import ROBOT_HINT
from emgpost.types import Demonstration, ExportOption, option_key


def _bound(name: str) -> face.Opt:
    """The ``Opt`` of a JobOptions field (its bounds are the ones checked and documented)."""
    opt: face.Opt = JobOptions.__dataclass_fields__[name].metadata["opt"]
    return opt


MAX_RATE_HZ = face.MAX_RATE_HZ  # sampled exports
MAX_FACETS = int(_bound("facets").hi or 0)  # inscribed polytope facets
MAX_N_START = int(_bound("n_start").hi or 0)  # before the read; after it, at most the number of samples
MAX_AXES = face.MAX_AXES  # entries of --vmax/--amax/--axis-scale
EXPORT_FLOATS_PER_SAMPLE = (
    64  # bytes/8 a sampled export holds per output sample (measured ~60: spline-json + samples-csv arrays and text)
)
FACET_FLOATS = 4  # float64 values per (sample, facet) row of an inscribed polytope (G row entries and h)


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise UsageError(f"{name} must be a number, got {value!r}")
    return float(value)


def _export_rates(opts: JobOptions) -> list[tuple[str, float]]:
    """(option name, value) of every ``rate`` in the export options, checked finite, positive and <= MAX_RATE_HZ."""
    out = []
    for exporter, table in (opts.export_options or {}).items():
        if not isinstance(table, dict) or table.get("rate") is None:
            continue
        name = "--rate (rate)" if exporter == "*" else f"export option {exporter}.rate"
        try:
            out.append((name, face.in_bounds(name, table["rate"], face.RATE)))
        except UsageError:
            raise UsageError(
                f"{name}: rate must be a positive number of Hz (finite, at most {MAX_RATE_HZ:g}); got {_shown(table['rate'])}"
            ) from None
    return out


def _output_duration(opts: JobOptions, demo: Demonstration) -> tuple[float, str]:
    """An estimate of the trajectory's duration (s) under its time law, and what it is."""
    duration = max(float(demo.duration), 0.0)
    if opts.time_law == "demo" or demo.n < 2:
        return duration, "demonstration"
    q = np.asarray(demo.q, dtype=np.float64)
    length = float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))  # the fit stays within ρ of this path
    if opts.time_law == "constant-speed":
        return length / opts.speed + opts.speed / opts.accel, "constant-speed trajectory (estimate)"
    return max(length / min(opts.vmax), 2.0 * math.sqrt(length / min(opts.amax))), "time-optimal trajectory (estimate)"


def check_sizes(opts: JobOptions, demo: Demonstration) -> None:
    """Refuse options whose arrays for this input would pass the memory limit (exit 2, with the estimate)."""
    limit = memory_limit()

    def refuse(name: str, need: float, what: str, fix: str) -> None:
        raise UsageError(
            f"{name}: {what} would need about {need / 1e9:.3g} GB, more than the {limit / 1e9:g} GB limit "
            f"(set $EMGPOST_MEMORY_LIMIT_GB to change it); {fix}"
        )

    if opts.n_start is not None and opts.n_start > demo.n:
        raise UsageError(f"--n-start (n_start) must be at most the number of samples ({demo.n}), got {opts.n_start}")
    duration, span = _output_duration(opts, demo)
    rates = _export_rates(opts)
    if (
        not rates and opts.time_law != "demo" and demo.duration > 0
    ):  # sampled exports default to the demonstration's rate
        rates = [(f"--time-law {opts.time_law} (--speed/--accel/--vmax/--amax)", (demo.n - 1) / float(demo.duration))]
    for name, rate in rates:
        need = duration * rate * EXPORT_FLOATS_PER_SAMPLE * 8.0
        if need > limit:
            most = limit / (max(duration, 1e-9) * EXPORT_FLOATS_PER_SAMPLE * 8.0)
            fix = (
                f"use a rate of at most {most:.4g} Hz"
                if name.startswith(("--rate", "export option"))
                else "use faster limits or --rate to sample less often"
            )
            refuse(name, need, f"{rate:g} Hz over the {duration:.4g} s {span} ({duration * rate:.3g} samples)", fix)
    if opts.facets is not None:
        need = float(demo.n) * opts.facets * FACET_FLOATS * 8.0
        if need > limit:
            most = max(3, int(limit / (max(demo.n, 1) * FACET_FLOATS * 8.0)))
            refuse(
                "--facets (facets)", need, f"{opts.facets} facets for {demo.n} samples", f"use at most {most} facets"
            )


def check_values(opts: JobOptions) -> None:
    """The option values alone: each field's own check (the messages that say more than its ``Opt`` bounds), the
    rules between fields (``emgpost.job.RULES``), then every field's ``Opt`` bounds (groups included)."""
    for check in (_check_tolerance, _check_smoothing, _check_search, _check_motion, _check_limits, _check_choices):
        check(opts)
    face.check_rules(opts, RULES)
    _check_tolerance_pairs(opts)
    face.check_bounds(opts)  # finite, and within each field's Opt; the messages above are the specific ones
    _export_rates(opts)
    memory_limit()


def _positive(name: str, value: Any) -> bool:
    return math.isfinite(_number(name, value)) and value > 0


def _check_tolerance(opts: JobOptions) -> None:
    for name, value in (("--rho-min", opts.rho_min), ("--rho-max", opts.rho_max)):
        if not _positive(name, value):
            raise UsageError(f"{name} (rho_min/rho_max) must be a positive length in metres, got {value}")
    if not _number("--safety", opts.safety) >= 0:
        raise UsageError(f"safety distance must be >= 0, got {opts.safety}")
    if opts.program_share is not None and not (
        math.isfinite(_number("--program-share", opts.program_share)) and 0 <= opts.program_share < 1
    ):
        raise UsageError(f"--program-share must be a share of the tolerance in [0, 1), got {opts.program_share}")


def _check_smoothing(opts: JobOptions) -> None:
    if opts.lam is not None and not (math.isfinite(_number("--lambda", opts.lam)) and opts.lam >= 0):
        raise UsageError(f"λ (--lambda) must be >= 0, got {opts.lam}")
    if opts.smoothing is not None and not (
        math.isfinite(_number("--smoothing", opts.smoothing)) and opts.smoothing >= 0
    ):
        raise UsageError(f"--smoothing must be >= 0, got {opts.smoothing}")


def _check_integer(flag: str, value: Any, least: int, most: int) -> None:
    """An integer option in [least, most] (``flag`` is how its messages name it)."""
    n = _number(f"{flag} ({flag[2:].replace('-', '_')})", value)
    if n < least:
        raise UsageError(f"{flag} must be at least {least}, got {value}")
    if n != int(n) or n > most:
        hint = " (and at most the number of samples)" if flag == "--n-start" else ""
        raise UsageError(
            f"{flag} ({flag[2:].replace('-', '_')}) must be an integer in [{least}, {most}]{hint}, got {value}"
        )


def _check_search(opts: JobOptions) -> None:
    if opts.n_start is not None:
        from emgpost.engine.search import MIN_N  # here: the search's module imports scipy.sparse, after the read

        _check_integer("--n-start", opts.n_start, MIN_N, MAX_N_START)
    if opts.n_ratio is not None and not _number("--n-ratio", opts.n_ratio) >= 1:
        raise UsageError(f"--n-ratio must be >= 1 sample per control point, got {opts.n_ratio}")
    if opts.facets is not None:
        _check_integer("--facets", opts.facets, 3, MAX_FACETS)


def _check_motion(opts: JobOptions) -> None:
    for name, value, what in (("--speed", opts.speed, "path speed"), ("--accel", opts.accel, "acceleration")):
        if not _positive(name, value):
            raise UsageError(f"{name} must be a positive {what}, got {value}")
    if opts.time_law != "demo":  # the time laws' module (numpy.polynomial with it) for a job that plans one only
        from emgpost.engine import timelaw

        if opts.time_law not in timelaw.LAWS:
            raise UsageError(f"unknown time law {opts.time_law!r}; valid: {', '.join(timelaw.LAWS)}")
    for name, value in (
        ("--orientation-tol-deg", opts.orientation_rho_min),
        ("--orientation-tol-deg", opts.orientation_rho_max),
    ):
        _number(name, value)
    for name, value in (("--joint-tol", opts.joint_rho_min), ("--joint-tol", opts.joint_rho_max)):
        _number(name, value)


def _positive_numbers(values: Any, most: float) -> bool:
    return all(
        not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= most for v in values
    )


def _check_limits(opts: JobOptions) -> None:
    for name, lim, top in (
        ("--vmax", opts.vmax, _bound("vmax").hi or 0.0),
        ("--amax", opts.amax, _bound("amax").hi or 0.0),
    ):
        if not lim or len(lim) > MAX_AXES or not _positive_numbers(lim, math.inf):
            raise UsageError(f"{name} must be positive limits (one value, or one per axis), got {list(lim)[:MAX_AXES]}")
        if max(lim) > top:
            raise UsageError(f"{name} limits must be at most {top:g}, got {max(lim):g}")
    if opts.axis_scale is not None and (
        len(opts.axis_scale) > MAX_AXES or not _positive_numbers(opts.axis_scale, AXIS_SCALE_MAX)
    ):
        raise UsageError(
            f"--axis-scale must be positive factors of at most {AXIS_SCALE_MAX:g}, one per axis, got {list(opts.axis_scale)[:MAX_AXES]}"
        )


def _check_choices(opts: JobOptions) -> None:
    if opts.strategy not in ("working-set", "full"):
        raise UsageError(f"unknown solve strategy {opts.strategy!r}; valid: working-set, full")
    if opts.search not in ("minimal", "fast", "linear"):
        raise UsageError(f"unknown N search {opts.search!r}; valid: minimal, fast, linear")
    if opts.cones not in ("exact", "inscribed"):
        raise UsageError(
            f"unknown --cones {opts.cones!r}; valid: exact (tangent-plane cuts on QP-only solvers), inscribed (polytopes)"
        )


def _check_tolerance_pairs(opts: JobOptions) -> None:
    """The largest orientation and joint tolerances (their order is a rule, ``emgpost.job.RULES``)."""
    for name, hi, k, top in (
        (
            "--orientation-tol-deg",
            opts.orientation_rho_max,
            math.degrees(1),
            math.radians(_bound("orientation_rho_min").hi or 180.0),
        ),
        ("--joint-tol", opts.joint_rho_max, 1.0, _bound("joint_rho_min").hi or 2 * math.pi),
    ):
        if hi > top:
            raise UsageError(f"{name} MAX must be at most {top * k:g}, got {hi * k:g}")


AXIS_SCALE_MAX = _bound("axis_scale").hi or 1e3


def _did_you_mean(name: str, choices: list[str]) -> str:
    return did_you_mean(name, choices)


def _declared(caps: Any) -> tuple[tuple[str, ...] | None, dict[str, ExportOption]]:
    """(the declared keys or None, the declarations with a schema) of an exporter's capabilities."""
    options = getattr(caps, "options", None)
    if options is None:
        return None, {}
    return tuple(option_key(o) for o in options), {o.key: o for o in options if isinstance(o, ExportOption)}


def _shown(value: Any, most: int = 60) -> str:
    """A given option value as the message quotes it: JSON-like, cut to ``most`` characters."""
    try:
        text = json.dumps(value, allow_nan=True, default=repr, ensure_ascii=False)
    except (TypeError, ValueError):
        text = repr(value)
    text = "".join(c if c.isprintable() else "?" for c in text)
    return text if len(text) <= most else text[: most - 1] + "…"


def _finite(value: Any) -> bool:
    """No NaN or infinity anywhere in a value (JSON Schema's bounds do not see NaN: every comparison with it fails)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(_finite(v) for v in value)
    if isinstance(value, Mapping):
        return all(_finite(v) for v in value.values())
    return True


def validator(schema: Mapping[str, Any], exporter: str) -> Any:
    """A draft 2020-12 validator of one declared schema, with JSON's own meanings on Python values: an integer is an
    int (not 3.0, not True), and a pattern ending in ``$`` ends the string (ECMA-262), not a line."""
    import re

    import jsonschema
    from jsonschema import validators

    base = jsonschema.Draft202012Validator
    checker = base.TYPE_CHECKER.redefine(
        "integer", lambda _checker, v: isinstance(v, int | np.integer) and not isinstance(v, bool)
    )

    def pattern(_validator: Any, patrn: str, instance: Any, _schema: Any) -> Any:
        if isinstance(instance, str) and not re.search(re.sub(r"(?<!\\)\$$", r"\\Z", patrn), instance):
            yield jsonschema.ValidationError(f"{instance!r} does not match {patrn!r}")

    cls = validators.extend(base, {"pattern": pattern}, type_checker=checker)
    try:
        base.check_schema(schema)
    except jsonschema.SchemaError as exc:
        raise PluginError(
            f"exporter {exporter!r} declares an option schema that is not JSON Schema: {exc.message}"
        ) from None
    return cls(schema)


def check_export_value(exporter: str, option: ExportOption, value: Any) -> None:
    """One given value against its declaration (exit 2: the exporter, the option, the value cut, what it accepts)."""
    if not _finite(value) or not validator(option.schema, exporter).is_valid(value):
        raise UsageError(
            f"exporter {exporter!r}: option {option.key}={_shown(value)}: must be {face.describe(option.schema)}"
            + (f"; {option.key}: {option.help}" if option.help else "")
            + "; see `emgpost backends`"
        )


def check_export_options(
    export_options: Mapping[str, Any], exporters: tuple[str, ...] | list[str], registry: Any
) -> None:
    """Every export option is one its exporter declares (``ExporterCapabilities.options``; None: not checked), and
    each value is one its declaration accepts (an ``ExportOption``; a plain key: its name only).

    ``*`` options go to every exporter of the job: each must be declared by at least one of them, and its value
    must be one that every exporter of the job declaring it accepts.
    """
    table = registry.objects["exporter"]
    declared = {name: _declared(obj.capabilities) for name, obj in table.items()}
    for exporter, opts in export_options.items():
        if not isinstance(opts, Mapping):
            continue
        if exporter == "*":
            _check_star_options(opts, export_options, exporters, declared)
            continue
        if exporter not in table:
            raise UsageError(
                f"export options for {exporter!r}: no exporter named {exporter!r} is installed"
                f"{_did_you_mean(exporter, sorted(table))}; installed: {', '.join(sorted(table)) or 'none'}"
            )
        _check_own_options(exporter, opts, declared[exporter])


_Declared = tuple[tuple[str, ...] | None, dict[str, ExportOption]]


def _check_own_options(exporter: str, opts: Mapping[str, Any], declared: _Declared) -> None:
    """One exporter's own options: declared keys, each value accepted by its declaration."""
    known_keys, schemas = declared
    if known_keys is None:
        return
    for key, value in opts.items():
        if key not in known_keys:
            raise UsageError(
                f"export option {exporter}.{key}: exporter {exporter!r} takes no option {key!r}"
                f"{_did_you_mean(key, list(known_keys))}; its options: {', '.join(known_keys) or 'none'} "
                "(`emgpost backends` lists them)"
            )
        if key in schemas:
            check_export_value(exporter, schemas[key], value)


def _check_star_options(
    opts: Mapping[str, Any],
    export_options: Mapping[str, Any],
    exporters: tuple[str, ...] | list[str],
    declared: dict[str, _Declared],
) -> None:
    """The ``*`` options: each value accepted by every exporter of the job that declares the key (and has no own
    value for it), and each key declared by at least one of them."""
    used = [declared[n] for n in exporters if n in declared]
    for key, value in opts.items():
        for name in exporters:
            own = export_options.get(name)
            if isinstance(own, Mapping) and key in own:
                continue  # the exporter's own value replaces the '*' one
            decl = declared.get(name, (None, {}))[1].get(key)
            if decl is not None:
                check_export_value(name, decl, value)
    if not used or any(keys is None for keys, _ in used):
        return  # an exporter that declares nothing may take any key
    known = sorted({k for keys, _ in used for k in keys or ()})
    for key in opts:
        if key not in known and key != face.RATE_KEY:  # --rate is for whichever sampled exports the job has
            raise UsageError(
                f"export option *.{key}: none of the job's exporters ({', '.join(exporters)}) takes {key!r}"
                f"{_did_you_mean(key, known)}; their options: {', '.join(known) or 'none'}"
            )


def check_solver_options(opts: JobOptions, registry: Any) -> None:
    """``--solver-option`` keys a backend takes, before the read: a fit that needs no constrained solve (the
    least-squares spline already inside every tolerance) would otherwise never show a typo to any backend.

    The named solver (or, with none named, each installed one until one takes them) solves a one-unknown probe
    with the options; a ``UsageError`` from every one is the user's (the first is raised).
    """
    if not opts.solver_options:
        return
    import scipy.sparse as sp

    from emgpost.types import ConeSpec, ConicProblem

    probe = ConicProblem(  # min ½x² s.t. x <= 1
        P=sp.csc_matrix(np.ones((1, 1))),
        c=np.zeros(1),
        A=sp.csc_matrix(np.ones((1, 1))),
        b=np.ones(1),
        cones=(ConeSpec(kind="nonneg", dim=1),),
    )
    first: UsageError | None = None
    for name in [opts.solver] if opts.solver else sorted(registry.objects["solver"]):
        try:
            registry.get("solver", name).solve(probe, x0=None, options=dict(opts.solver_options))
        except UsageError as exc:
            first = first or exc
        except Exception:  # a backend that fails the probe itself says nothing about the keys
            return
        else:
            return
    if first is not None:
        raise first


def check_plugins(opts: JobOptions, registry: Any) -> None:
    """The plugins the options name are installed, and the exporter options are theirs."""
    if opts.reader:
        registry.get("reader", opts.reader)
    registry.get("mapper", opts.mapper)
    if opts.constraints:
        registry.get("constraint", opts.constraints)
    if opts.solver:
        registry.get("solver", opts.solver)
    for name in opts.exporters:
        registry.get("exporter", name)
    check_export_options(opts.export_options, opts.exporters, registry)
    check_solver_options(opts, registry)


def check_options(opts: JobOptions, host: Any = None) -> None:
    """Everything about the options that can be known before the read (the plugins when ``host`` is given)."""
    check_values(opts)
    if host is not None:
        check_plugins(opts, host.registry)


def check_out(out: Path) -> None:
    """--out can be made: it is a folder or does not exist, and its nearest existing ancestor is a folder emgpost may
    write in (root may write anywhere: os.access says so)."""
    long = next((part for part in Path(out).parts if len(os.fsencode(part)) > atomic.NAME_MAX), None)
    if long is not None:
        raise UsageError(
            f"--out: the folder name {long[:40]}… is {len(os.fsencode(long))} bytes, and a file system takes at most "
            f"{atomic.NAME_MAX}; choose a shorter --out"
        )
    if os.path.lexists(out) and (Path(out).is_symlink() or not Path(out).is_dir()):
        raise UsageError(f"output {out} exists and is not a directory; choose another --out")
    parent = Path(os.path.abspath(out)).parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(
            f"cannot write the output directory {out}: {parent} is a file, not a folder; choose another --out"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write the output directory {out}: {parent} is not writable; choose another --out")


def check_job(job: Job, host: Any) -> None:
    """What a job must pass before its input is opened: the options, the plugins and the output folder."""
    check_options(job.options, host)
    if not (os.path.isdir(job.out)):  # isdir, unlike Path.exists, says False of a name too long to be a file
        check_out(job.out)


def check_demo(opts: JobOptions, demo: Demonstration, host: Any = None) -> None:
    """Right after the read, before the fit: the sizes this input asks for, and every exporter takes its kind and axes."""
    check_sizes(opts, demo)
    if host is None:
        return
    if opts.constraints:
        dims = tuple(getattr(host.registry.get("constraint", opts.constraints).capabilities, "dims", ()) or ())
        if dims and demo.dim not in dims:
            raise UsageError(
                f"{demo.source or 'the input'}: the {opts.constraints} constraint takes "
                f"{' or '.join(f'{d}-D' for d in dims)} demonstrations, this one has {demo.dim} axes "
                f"({', '.join(demo.axes)}); use -c box or -c ball"
            )
    for name in opts.exporters:
        caps = host.registry.get("exporter", name).capabilities
        kinds = tuple(getattr(caps, "kinds", ()) or ())
        # a program of Cartesian tool poses takes a joint demonstration on a robot: FK of its joint path
        program = getattr(caps, "controller_path", False) and "cartesian" in kinds and demo.kind == "joint"
        if kinds and demo.kind not in kinds and not (program and (opts.robot or opts.robot_urdf)):
            raise UsageError(
                f"exporter {name!r} takes {' or '.join(kinds)} demonstrations, but {demo.source or 'the input'} is a "
                f"{demo.kind} demonstration (axes {', '.join(demo.axes)}); "
                + (f"{ROBOT_HINT}; or " if program else "")
                + f"drop -e {name} or export with spline-json / samples-csv"
            )
        axes = getattr(caps, "axes", None)
        if axes is not None and demo.kind == "cartesian" and tuple(demo.axes) != tuple(axes):
            raise UsageError(
                f"exporter {name!r} needs a {len(axes)}-D Cartesian demonstration with axes {', '.join(axes)}, "
                f"but {demo.source or 'the input'} has axes {', '.join(demo.axes)}; drop -e {name} or export with "
                "spline-json / samples-csv"
            )
