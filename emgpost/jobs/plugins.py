"""Plugin manager and registry.

Entry points in the ``emgpost`` group are loaded one by one, so a plugin that
fails to import, registers something invalid or repeats a name is reported
with its reason and the rest keep working (pytest's ``skipped_plugins``).

Control (environment, read at load time):

- ``EMGPOST_DISABLE_PLUGIN_AUTOLOAD=1`` loads no entry points except those
  named in ``EMGPOST_PLUGINS``;
- ``EMGPOST_PLUGINS=csv,clarabel`` loads only these (entry-point or
  distribution names);
- ``EMGPOST_BLOCK_PLUGINS=piqp`` never loads these;
- ``EMGPOST_REQUIRED_PLUGINS=emgpost-fanuc`` makes a missing or broken one fatal.

The CLI's global options ``--no-plugin-autoload``, ``--plugins``,
``--block-plugin`` and ``--require-plugin`` do the same per invocation.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import FunctionType, MethodType, ModuleType
from typing import TYPE_CHECKING, Any

import pluggy

from emgpost import hookspecs
from emgpost.errors import BackendNotFound, PluginError, did_you_mean
from emgpost.jobs import defaults, entrypoints

if TYPE_CHECKING:
    from emgpost import contracts

log = logging.getLogger("emgpost.jobs.plugins")

GROUP = "emgpost"  # the entry-point group, and pluggy's project name
IMPL = GROUP + "_impl"  # the attribute @hookimpl sets on a hook implementation
HOOKABLE = (FunctionType, MethodType, staticmethod, classmethod)  # what pluggy takes from a module as a hook
HOST_DISTRIBUTION = "emgpost"  # the distribution of the host and its first-party plugins
# The first-party plugins (entry points of HOST_DISTRIBUTION) that implement register_commands: none. The CLI's
# command list imports only these and the third-party plugins (tests/jobs/test_entrypoints.py holds the list).
FIRST_PARTY_COMMANDS: frozenset[str] = frozenset()
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_.+-]*$")
REGISTRATION_HOOKS = {
    "register_readers": "reader",
    "register_stiffness_mappers": "mapper",
    "register_constraint_sets": "constraint",
    "register_solvers": "solver",
    "register_exporters": "exporter",
    "register_robots": "robot",
}
KIND_TITLES = {
    "reader": "reader",
    "mapper": "stiffness mapper",
    "constraint": "constraint set",
    "solver": "solver",
    "exporter": "exporter",
    "robot": "robot model",
}


@dataclass(slots=True, kw_only=True)
class PluginInfo:
    """One plugin as loaded (or not)."""

    name: str  # entry-point name, or the module name for explicit plugins
    module: str
    distribution: str | None = None
    version: str | None = None
    status: str = "loaded"  # loaded | failed | blocked | not-selected
    errors: list[str] = field(default_factory=list)
    hooks: list[str] = field(default_factory=list)
    provides: list[str] = field(default_factory=list)  # "solver:piqp", ...

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form: every field, the lists copied."""
        return dataclasses.asdict(self)


@dataclass(slots=True)
class Registry:
    """Everything the loaded plugins registered, by kind and name."""

    readers: dict[str, contracts.Reader] = field(default_factory=dict)
    mappers: dict[str, contracts.StiffnessMapper] = field(default_factory=dict)
    constraint_sets: dict[str, contracts.ConstraintSet] = field(default_factory=dict)
    solvers: dict[str, contracts.SolverBackend] = field(default_factory=dict)
    exporters: dict[str, contracts.Exporter] = field(default_factory=dict)
    robots: dict[str, contracts.RobotModel] = field(default_factory=dict)
    origin: dict[tuple[str, str], str] = field(default_factory=dict)  # (kind, name) -> plugin name
    plugins: dict[str, PluginInfo] = field(default_factory=dict)
    mapper_takes_times: dict[str, bool] = field(
        default_factory=dict
    )  # name -> map() accepts t= (contracts.takes_times)
    # the same tables by kind (contracts.KINDS), for the code that takes the kind as data
    objects: dict[str, dict[str, Any]] = field(init=False)

    def __post_init__(self) -> None:
        self.objects = {  # in the order of contracts.KINDS (tests/jobs/test_plugins.py holds it)
            "reader": self.readers,
            "mapper": self.mappers,
            "constraint": self.constraint_sets,
            "solver": self.solvers,
            "exporter": self.exporters,
            "robot": self.robots,
        }

    def get(self, kind: str, name: str) -> Any:
        """The object of ``kind`` called ``name``, or ``BackendNotFound`` listing the choices."""
        table = self.objects[kind]
        if name in table:
            return table[name]
        choices = ", ".join(sorted(table)) or "none"
        hint = did_you_mean(str(name), sorted(table))
        raise BackendNotFound(
            f"no {KIND_TITLES[kind]} named {name!r} is installed{hint} (valid choices: {choices}); "
            "`emgpost backends` lists them; for another one, install the plugin that provides it"
        )

    def failures(self) -> list[PluginInfo]:
        """Plugins that failed to load or registered something invalid."""
        return [p for p in self.plugins.values() if p.errors]


def checked_name(kind: str, obj: Any) -> str:
    """Validate a registered object; return its name or raise ``PluginError`` with the reason."""
    from emgpost import contracts
    from emgpost.types import ExportOption, option_key

    protocol, caps_type = contracts.KINDS[kind]
    title = KIND_TITLES[kind]
    name = getattr(obj, "name", None)
    if not isinstance(name, str) or not NAME_RE.match(name):
        article = "an" if title[0] in "aeiou" else "a"
        raise PluginError(
            f"registered {article} {title} without a valid name (got {name!r}; use lower-case letters, digits, "
            "'-', '_')"
        )
    missing = [m for m in contracts.METHODS[kind] if not callable(getattr(obj, m, None))]
    if missing:
        raise PluginError(f"{title} {name!r} does not implement {protocol.__name__} (missing: {', '.join(missing)})")
    caps = getattr(obj, "capabilities", None)
    if not isinstance(caps, caps_type):
        raise PluginError(f"{title} {name!r} has capabilities {type(caps).__name__}, expected {caps_type.__name__}")
    declared: Any = caps  # an instance of caps_type, which mypy cannot narrow to from a variable
    if kind == "solver" and not declared.cones <= {"zero", "nonneg", "soc"}:
        raise PluginError(f"solver {name!r} declares unknown cones {sorted(declared.cones)}")
    if kind == "exporter" and declared.options is not None:
        bad = [
            o for o in declared.options if not isinstance(o, str | ExportOption) or not isinstance(option_key(o), str)
        ]
        if bad or not isinstance(declared.options, tuple):
            raise PluginError(
                f"exporter {name!r} declares options {bad or declared.options!r}: expected a tuple of keys or "
                "emgpost.types.ExportOption"
            )
    if kind == "mapper" and not declared.monotone:
        raise PluginError(f"stiffness mapper {name!r} is not monotone non-increasing; emgpost requires that")
    return name


class Manager(pluggy.PluginManager):
    """pluggy's manager, with a quick answer for a module's attributes that cannot be hooks.

    pluggy looks at every attribute of a registered plugin with ``inspect.getattr_static`` (descriptors are
    not run), ~15 µs each: 600 attributes over the first-party plugins, 5-10 ms of every start-up. A module's
    attributes are its ``__dict__``, and pluggy takes only a function, a bound method, a staticmethod or a
    classmethod from there; anything else (a class, a constant, an ``emgpost.lazy`` stand-in, which must not
    be touched) is not a hook, and the rest go to pluggy as before. Nothing is read off the values.
    """

    def parse_hookimpl_opts(self, plugin: Any, name: str) -> Any:
        """None for a module attribute pluggy would not take; pluggy's own answer otherwise."""
        if isinstance(plugin, ModuleType) and not isinstance(vars(plugin).get(name), HOOKABLE):
            return None
        return super().parse_hookimpl_opts(plugin, name)


class Host:
    """The pluggy manager plus the validated registry built from it.

    A plugin's registration hooks run when the registry is first read, not when the plugin is added: the
    objects they register (and the modules defining them) are not needed for ``--help`` or for a plugin's
    ``register_commands``.
    """

    def __init__(self) -> None:
        self.pm = Manager(GROUP)
        self.pm.add_hookspecs(hookspecs)
        self.pm.register(defaults, name="emgpost.jobs.defaults")
        self._registry = Registry()
        self._pending: list[tuple[object, PluginInfo]] = []  # added, their registration hooks not yet called

    @property
    def registry(self) -> Registry:
        """Everything the plugins registered (their registration hooks called now if they were not yet)."""
        while self._pending:
            plugin, info = self._pending.pop(0)
            self._register_objects(plugin, info)
        return self._registry

    @property
    def hook(self) -> Any:
        """The hook relay (``host.hook.select_solver(...)``)."""
        return self.pm.hook

    def add(self, plugin: object, info: PluginInfo) -> None:
        """Register one plugin module/object; what it registers is collected when the registry is read."""
        self._registry.plugins[info.name] = info
        unknown = [
            attr
            for attr in dir(plugin)
            if not hasattr(hookspecs, attr)
            and _marked(plugin, attr)
            and self.pm.parse_hookimpl_opts(plugin, attr) is not None
        ]
        if unknown:
            info.status = "failed"
            info.errors.append(
                f"implements unknown hook(s) {', '.join(unknown)} (typo? valid: {', '.join(sorted(REGISTRATION_HOOKS))}, ...)"
            )
            return
        try:
            self.pm.register(plugin, name=info.name)
        except Exception as exc:  # pluggy validation or a duplicate plugin name
            info.status = "failed"
            info.errors.append(f"{type(exc).__name__}: {exc}")
            return
        info.hooks = sorted(h.name for h in self.pm.get_hookcallers(plugin) or [])
        self._pending.append((plugin, info))

    def _register_objects(self, plugin: object, info: PluginInfo) -> None:
        for hook_name, kind in REGISTRATION_HOOKS.items():
            for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
                if impl.plugin is plugin:
                    self._collect(impl.function, kind, info)

    def _collect(self, function: Callable[..., Any], kind: str, info: PluginInfo) -> None:
        def register(obj: Any) -> None:
            try:
                name = checked_name(kind, obj)
                if name in self._registry.objects[kind]:
                    other = self._registry.origin[(kind, name)]
                    raise PluginError(f"{KIND_TITLES[kind]} {name!r} is already registered by plugin {other!r}")
            except PluginError as exc:
                info.errors.append(str(exc))
                log.warning("plugin %r: %s", info.name, exc)
                return
            self._registry.objects[kind][name] = obj
            self._registry.origin[(kind, name)] = info.name
            if kind == "mapper":  # looked at once: the pipeline then passes t= only to mappers that take it
                from emgpost import contracts

                self._registry.mapper_takes_times[name] = contracts.takes_times(obj)
            info.provides.append(f"{kind}:{name}")

        try:
            function(register=register)
        except Exception as exc:  # a plugin's bug must not stop the others
            info.errors.append(f"{function.__name__} raised {type(exc).__name__}: {exc}")
            log.warning("plugin %r: %s raised %s", info.name, function.__name__, exc)
        if info.errors and not info.provides:
            info.status = "failed"


def _marked(plugin: object, attr: str) -> bool:
    """Cheap pre-test for ``parse_hookimpl_opts``: a routine carrying the ``@hookimpl`` mark (pluggy's own test follows)."""
    try:
        obj = getattr(plugin, attr)
    except Exception:  # pluggy skips what it cannot get, too
        return False
    return callable(obj) and hasattr(obj, IMPL)


def _dist_name_version(dist: Any, cache: dict[Any, tuple[str | None, str | None]]) -> tuple[str | None, str | None]:
    """(name, version) of an entry point's distribution, its METADATA parsed once per distribution.

    Every ``ep.dist`` is a new object and ``.name`` / ``.version`` parse METADATA
    (emgpost's holds the README) each time: 13 first-party entry points would
    parse it 26 times at every start-up.
    """
    if dist is None:
        return None, None
    key = getattr(dist, "_path", None) or id(dist)
    if key not in cache:
        cache[key] = _name_version(dist)
    return cache[key]


def _name_version(dist: Any) -> tuple[str | None, str | None]:
    """Name and Version from METADATA's header lines alone; the whole parse only where they are not both there.

    METADATA is an email-style header block and then the description (emgpost's is its README):
    ``dist.metadata`` parses all of it, 5 ms of every start-up for two fields of the first lines.
    """
    try:
        text = dist.read_text("METADATA") or dist.read_text("PKG-INFO") or ""
    except Exception:  # an unreadable distribution: the full parse says what it can
        text = ""
    found: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            break  # the end of the header block
        name, sep, value = line.partition(":")
        if sep and name in ("Name", "Version") and name not in found and not line[0].isspace():
            found[name] = value.strip()
    if len(found) == 2:
        return found["Name"], found["Version"]
    meta = dist.metadata
    return meta["Name"], meta["Version"]


def _split(value: str | None) -> set[str]:
    return {v.strip() for v in (value or "").split(",") if v.strip()}


def check_required(host: Host, required: Iterable[str]) -> None:
    """PluginError (exit 2) naming each required plugin that is not loaded, and why."""
    required = list(required)
    if not required:
        return  # the registry (every plugin's registration hooks) is read only when a plugin is required
    problems = []
    for name in required:
        infos = [p for p in host.registry.plugins.values() if name in (p.name, p.distribution)]
        loaded = [p for p in infos if p.status == "loaded" and not p.errors]
        if loaded:
            continue
        if not infos:
            problems.append(f"{name!r} is not installed")
        else:
            problems.append(
                f"{name!r} is {infos[0].status}" + (f": {'; '.join(infos[0].errors)}" if infos[0].errors else "")
            )
    if problems:
        err = PluginError(
            "required plugin " + ", ".join(problems) + "; install it or drop it from the required plugins"
        )
        err.exit_code = 2
        raise err


def load(
    *,
    entry_points: bool | None = None,
    only: Iterable[str] | None = None,
    blocked: Iterable[str] = (),
    modules: Iterable[ModuleType | object] = (),
    environ: Mapping[str, str] | None = None,
    required: Iterable[str] = (),
    commands_only: bool = False,
) -> Host:
    """Build a host: entry points (subject to the environment), then ``modules``; check ``required``.

    ``commands_only``: a host for ``register_commands`` alone (the CLI's command list), which skips the
    host's own plugins that add no command (:data:`FIRST_PARTY_COMMANDS`) and checks no required plugin.
    """
    env = os.environ if environ is None else environ
    only_set = set(only) if only is not None else (_split(env.get("EMGPOST_PLUGINS")) or None)
    blocked_set = set(blocked) | _split(env.get("EMGPOST_BLOCK_PLUGINS"))
    if entry_points is None:
        entry_points = env.get("EMGPOST_DISABLE_PLUGIN_AUTOLOAD", "") not in ("1", "true", "yes")
    host = Host()
    dists: dict[Any, tuple[str | None, str | None]] = {}
    for ep in sorted(entrypoints.select(GROUP), key=lambda e: e.name):
        dist, version = _dist_name_version(ep.dist, dists)
        info = PluginInfo(name=ep.name, module=ep.value, distribution=dist, version=version)
        names = {ep.name, dist or ""}
        if names & blocked_set:
            info.status = "blocked"
            host._registry.plugins[ep.name] = info
            continue
        selected = (only_set is None and entry_points) or bool(only_set and names & only_set)
        selected = selected and not (
            commands_only and dist == HOST_DISTRIBUTION and ep.name not in FIRST_PARTY_COMMANDS
        )
        if not selected:
            info.status = "not-selected"
            host._registry.plugins[ep.name] = info
            continue
        if ep.name in host._registry.plugins:
            info.status = "failed"
            info.errors.append(
                f"entry point name {ep.name!r} is also used by {host._registry.plugins[ep.name].distribution}"
            )
            host._registry.plugins[f"{ep.name}@{dist}"] = info
            continue
        try:
            plugin = ep.load()
        except Exception as exc:  # ImportError, SyntaxError, anything at import time
            info.status = "failed"
            info.errors.append(f"could not import {ep.value}: {type(exc).__name__}: {exc}")
            host._registry.plugins[ep.name] = info
            log.warning("plugin %r failed to load: %s", ep.name, exc)
            continue
        host.add(plugin, info)
    for module in modules:
        mod_name = getattr(module, "__name__", type(module).__name__)
        host.add(module, PluginInfo(name=mod_name, module=mod_name, distribution=None, version=None))
    if not commands_only:
        check_required(host, [*required, *_split(env.get("EMGPOST_REQUIRED_PLUGINS"))])
    return host
