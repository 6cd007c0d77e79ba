"""Every exporter option is a declared, bounded value, checked before the read.

Parametrised over the live registry, so an installed third-party exporter (the Fanuc example) is held to it
too. "Before the read" is proved with an input that does not exist: the error must be the option's, not the
missing file's.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from emgpost import options as face
from emgpost.app import cli
from emgpost.errors import UsageError
from emgpost.jobs import options as checks
from emgpost.jobs import plugins
from emgpost.types import ExporterCapabilities, ExportOption

HOST = plugins.load(environ={})
EXPORTERS = sorted(HOST.registry.objects["exporter"])
DECLARED = [
    (name, o)
    for name in EXPORTERS
    for o in HOST.registry.objects["exporter"][name].capabilities.options or ()
    if isinstance(o, ExportOption)
]
IDS = [f"{n}.{o.key}" for n, o in DECLARED]

# values no bounded declaration may take: huge, negative, long, not a number, of the wrong type
HOSTILE: list[Any] = [1e308, -1e308, -1, "x" * 10_000, float("nan"), float("inf"), {"k": 1}, [1e308] * 6, [[0]] * 4]


def _first_party(name: str) -> bool:
    return HOST.registry.origin[("exporter", name)] in {
        "spline",
        "poses",
        "robots",
        "ros2export",
        "fmu",
        "report",
        "fanuc",
    }


@pytest.mark.parametrize("name", EXPORTERS)
def test_every_option_is_declared_with_a_bounded_schema(name: str) -> None:
    caps = HOST.registry.objects["exporter"][name].capabilities
    assert caps.options is not None, f"{name} declares no options"
    if _first_party(name):  # a third party may still declare plain keys (checked for name only)
        plain = [o for o in caps.options if isinstance(o, str)]
        assert not plain, f"{name}: options declared by key only: {plain}"
    for o in caps.options:
        if isinstance(o, ExportOption):
            assert face.unbounded(o.schema, o.key) == [], f"{name}: {face.unbounded(o.schema, o.key)}"
            assert o.help, f"{name}.{o.key} has no help"
            checks.validator(o.schema, name)  # a valid JSON Schema (a PluginError otherwise)


def test_the_fanuc_example_is_installed_and_bounded() -> None:
    if "fanuc-ls" not in EXPORTERS:
        pytest.skip("examples/emgpost-fanuc is not installed")
    decl = {o.key: o for o in HOST.registry.objects["exporter"]["fanuc-ls"].capabilities.options}
    assert decl["uframe"].schema == face.integer(0, 9) and decl["utool"].schema == face.integer(1, 10)


@pytest.mark.parametrize(("name", "option"), DECLARED, ids=IDS)
def test_out_of_bounds_values_are_refused_before_the_read(
    name: str, option: ExportOption, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "no-such-recording.csv"
    for value in HOSTILE:
        text = value if isinstance(value, str) else json.dumps(value)  # NaN, Infinity: as --export-option parses them
        rc = cli.main(
            ["run", str(missing), "--out", str(tmp_path / "out"), "-q", "-e", name, "--export-option"]
            + [f"{name}.{option.key}={text}"]
        )
        err = capsys.readouterr().err.strip()
        assert rc == 2, (value, err)
        lines = err.splitlines()
        assert len(lines) == 1, err
        if option.key == face.RATE_KEY:  # every sampled export's rate has its own message (--rate's), first
            assert lines[0].startswith(f"Error: export option {name}.rate: rate must be a positive number"), err
        else:
            assert lines[0].startswith(f"Error: exporter '{name}': option {option.key}="), err
            assert "must be" in err and "emgpost backends" in err, err
        assert "no-such-recording" not in err, err
        assert len(err) < 600, f"the value is not cut: {len(err)} characters"
    assert not (tmp_path / "out").exists()


def _numbers(schema: dict[str, Any]) -> list[dict[str, Any]]:
    """The number/integer schemas at the top of a declaration or among its alternatives."""
    alts = schema.get("anyOf", [schema])
    return [s for s in alts if s.get("type") in ("number", "integer")]


@pytest.mark.parametrize(("name", "option"), [d for d in DECLARED if _numbers(dict(d[1].schema))], ids=lambda d: str(d))
def test_numbers_are_taken_up_to_their_bounds_and_refused_past_them(name: str, option: ExportOption) -> None:
    reg = HOST.registry
    for s in _numbers(dict(option.schema)):
        lo = s.get("minimum", s.get("exclusiveMinimum"))
        hi = s.get("maximum", s.get("exclusiveMaximum"))
        step = 1 if s["type"] == "integer" else max(abs(hi - lo) * 1e-6, 1e-9)
        inside = [lo if "minimum" in s else lo + step, hi if "maximum" in s else hi - step]
        outside = [lo - step if "minimum" in s else lo, hi + step if "maximum" in s else hi]
        for v in inside:
            checks.check_export_options({name: {option.key: v}}, [name], reg)
        for v in outside:
            with pytest.raises(UsageError, match=rf"option {option.key}="):
                checks.check_export_options({name: {option.key: v}}, [name], reg)
        if s["type"] == "integer":  # 3.0 and True are not integers, as the exporters' own checks say
            for v in (float(inside[0]), True):
                with pytest.raises(UsageError, match=rf"option {option.key}="):
                    checks.check_export_options({name: {option.key: v}}, [name], reg)


def test_star_options_are_checked_against_every_exporter_that_declares_them() -> None:
    reg = HOST.registry
    checks.check_export_options({"*": {"speed": 0.5}}, ["krl", "urscript"], reg)
    with pytest.raises(UsageError, match=r"exporter 'krl': option speed=3: must be demo or a number in \(0, 2\]"):
        checks.check_export_options({"*": {"speed": 3}}, ["krl", "urscript"], reg)
    checks.check_export_options(
        {"*": {"speed": 3}, "krl": {"speed": 1}, "urscript": {"speed": 1}}, ["krl", "urscript"], reg
    )
    with pytest.raises(UsageError, match=r"exporter 'rapid': option tool=7"):  # rapid's tool is a name, krl's a number
        checks.check_export_options({"*": {"tool": 7}}, ["krl", "rapid"], reg)


def test_the_issues_examples(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = str(tmp_path / "rec.csv")
    args = ["run", missing, "--out", str(tmp_path / "o"), "-q", "-e", "urscript"]
    assert cli.main([*args, "--export-option", "urscript.feature=[1e308,0,0,0,0,0]"]) == 2
    err = capsys.readouterr().err
    assert "exporter 'urscript': option feature=[1e+308, 0, 0, 0, 0, 0]: must be 6 values" in err, err
    if "fanuc-ls" in EXPORTERS:
        assert (
            cli.main(["run", missing, "--out", str(tmp_path / "o"), "-e", "fanuc-ls", "--set", "fanuc-ls.uframe=99"])
            == 2
        )
        assert "exporter 'fanuc-ls': option uframe=99: must be an integer in 0..9" in capsys.readouterr().err


def test_config_check_refuses_an_out_of_bounds_value_in_a_job_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    job = tmp_path / "job.toml"
    job.write_text('exporters = ["krl"]\n[export_options.krl]\ntool = 99\n', encoding="utf-8")
    assert cli.main(["config", "check", str(job)]) == 2
    err = capsys.readouterr().err
    assert "option tool=99: must be an integer in 1..16" in err and len(err.strip().splitlines()) == 1, err
    job.write_text('exporters = ["urscript"]\n[export_options.urscript]\nacceleration = nan\n', encoding="utf-8")
    assert cli.main(["config", "check", str(job)]) == 2
    assert "option acceleration=NaN: must be a number in [0.001, 5]" in capsys.readouterr().err


def test_plain_keys_of_a_third_party_exporter_are_checked_by_name_only() -> None:
    class Plain:
        name = "plain-test"
        capabilities = ExporterCapabilities(
            outputs=("x.txt",), options=("anything", ExportOption("n", face.integer(1, 3), "n"))
        )

        def export(self, trajectory: Any, out_dir: Path, options: Any) -> list[Path]:
            return []

    class Registry:
        objects = {"exporter": {"plain-test": Plain()}}

    checks.check_export_options({"plain-test": {"anything": 1e308}}, ["plain-test"], Registry())
    with pytest.raises(UsageError, match="option n=4: must be an integer in 1..3"):
        checks.check_export_options({"plain-test": {"n": 4}}, ["plain-test"], Registry())
    with pytest.raises(UsageError, match="takes no option 'other'"):
        checks.check_export_options({"plain-test": {"other": 1}}, ["plain-test"], Registry())


def test_unbounded_finds_what_is_missing() -> None:
    assert face.unbounded({"type": "number", "minimum": 0})
    assert face.unbounded({"type": "number", "minimum": 0, "maximum": math.inf})
    assert face.unbounded({"type": "string"})
    assert face.unbounded({"type": "array", "items": {"type": "number", "minimum": 0, "maximum": 1}})
    assert face.unbounded(face.any_of(face.choice("a"), {"type": "integer"}))
    assert not face.unbounded(face.any_of(face.choice("a"), face.integer(0, 3)))
    assert not face.unbounded(face.numbers(face.number(0, 1), face.text(3)))


def test_backends_lists_the_declarations(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["backends"]) == 0
    out = capsys.readouterr().out
    assert "exporter options" in out
    assert any(line.split()[:2] == ["krl", "tool"] and "an integer in 1..16" in line for line in out.splitlines())
    assert cli.main(["backends", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    krl = next(b for b in doc["backends"] if b["name"] == "krl")
    assert {"key": "tool", "accepts": "an integer in 1..16"}.items() <= next(
        o for o in krl["options"] if o["key"] == "tool"
    ).items()
    assert "tool" in krl["capabilities"]["options"]


# ---- the exporters' own checks at export time agree with their declarations at the edges

CHEAP = {"krl", "rapid", "urscript", "urscript-servoj", "poses-csv", "poses-json", "ros2-mcap", "fanuc-ls"}
TOGETHER = {("krl", "status"): {"turn": 0}, ("krl", "turn"): {"status": 0}}  # declared separately, given together


def _edges(schema: dict[str, Any]) -> list[Any]:
    """The extreme values a declaration accepts: each number's bounds (just inside an open one), per array item."""
    out: list[Any] = []
    for s in schema.get("anyOf", [schema]):
        if s.get("type") in ("number", "integer"):
            lo = s.get("minimum", s.get("exclusiveMinimum"))
            hi = s.get("maximum", s.get("exclusiveMaximum"))
            step = 1 if s["type"] == "integer" else max(abs(hi - lo) * 1e-6, 1e-9)
            out += [lo if "minimum" in s else lo + step, hi if "maximum" in s else hi - step]
        elif s.get("type") == "array" and "prefixItems" in s:
            items = [_edges(i) for i in s["prefixItems"]]
            if all(items):
                out += [[e[0] for e in items], [e[-1] for e in items]]
    return out


EDGES = [
    (name, o, v)
    for name, o in DECLARED
    if name in CHEAP and o.key != face.RATE_KEY  # rate: the job's --rate bounds (a 100 kHz stream is not cheap)
    for v in _edges(dict(o.schema))
    if not (o.key == "orientation" and isinstance(v, list))  # 4 numbers at ±1 are no unit quaternion (norm 2)
]


@pytest.mark.parametrize(("name", "option", "value"), EDGES, ids=[f"{n}.{o.key}={v}" for n, o, v in EDGES])
def test_the_exporter_takes_every_edge_value_it_declares(
    name: str, option: ExportOption, value: Any, reference_trajectory: Any, tmp_path: Path
) -> None:
    exporter = HOST.registry.objects["exporter"][name]
    given = {option.key: value, **TOGETHER.get((name, option.key), {})}
    checks.check_export_options({name: given}, [name], HOST.registry)  # taken before the read
    try:
        paths = exporter.export(reference_trajectory, tmp_path, given)
    except UsageError as exc:  # what the input makes of it may still refuse (a point budget), never the bound itself
        assert not re.search(rf"\b{option.key}\b[^;]*\bmust\b", str(exc)), str(exc)
        return
    assert paths
