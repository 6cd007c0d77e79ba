"""Batch output folders planned over the whole tree: one per input, none inside another."""

from __future__ import annotations

import json
import unicodedata
from pathlib import Path, PurePosixPath

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emgpost.app import cli, outplan
from emgpost.testing.synth import experiment1_demo, write_csv


def _folded(p: Path) -> tuple[str, ...]:
    return tuple(outplan.fold(part) for part in p.parts)


def test_a_file_beside_a_folder_of_its_stem_keeps_both_outputs(tmp_path: Path) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    (src / "a").mkdir(parents=True)
    write_csv(experiment1_demo(duration=2.0, rate=50.0, seed=1), src / "a.csv")
    write_csv(experiment1_demo(duration=2.0, rate=50.0, seed=2), src / "a" / "b.csv")
    assert cli.main(["batch", str(src), "--out", str(out), "-j", "1", "-q", "-e", "spline-json", "--no-report"]) == 0
    sources = {}
    for m in out.rglob("manifest.json"):
        sources[m.parent.relative_to(out).as_posix()] = json.loads(m.read_text())["input"]["path"]
    assert sorted(sources) == ["a/b", "a_csv"], sources
    assert Path(sources["a_csv"]).name == "a.csv" and Path(sources["a/b"]).name == "b.csv"
    # a second run finds both current and converts nothing again, so the plan is stable
    assert cli.main(["batch", str(src), "--out", str(out), "-j", "1", "-q", "-e", "spline-json", "--no-report"]) == 0
    assert sorted(m.parent.relative_to(out).as_posix() for m in out.rglob("manifest.json")) == ["a/b", "a_csv"]


def test_twins_by_case_and_normalisation_get_folders_of_their_own(tmp_path: Path) -> None:
    nfc, nfd = unicodedata.normalize("NFC", "é"), unicodedata.normalize("NFD", "é")
    names = [f"{nfc}.csv", f"{nfd}.csv", "A.csv", "a.csv", "a.bag", f"{nfc}/x.csv", f"{nfd}/x.csv", "a/y.csv"]
    inputs = [tmp_path / n for n in names]
    plan = outplan.plan_outputs(inputs, tmp_path, tmp_path / "out")
    assert outplan.overlapping([str(v) for v in plan.values()]) is None
    assert len({_folded(v) for v in plan.values()}) == len(inputs)
    assert plan[tmp_path / "a/y.csv"] == tmp_path / "out/a/y"  # folders keep their mirrored names
    assert plan[tmp_path / f"{nfd}/x.csv"].parent.name == f"{nfd}-2"


def test_overlapping_names_the_pair() -> None:
    assert outplan.overlapping(["/o/a", "/o/b", "/o/a/b"]) == ("/o/a", "/o/a/b")
    assert outplan.overlapping(["/o/A", "/o/a"]) is not None
    assert outplan.overlapping(["/o/ab", "/o/a"]) is None


_PARTS = st.sampled_from(["a", "A", "b", "a_csv", "a_bag", "x.y", unicodedata.normalize("NFD", "é"), "é", "demo"])
_SUFFIX = st.sampled_from([".csv", ".bag", ".mcap", ".db3", ".CSV"])
_TREE = st.lists(
    st.tuples(st.lists(_PARTS, max_size=3), _PARTS, _SUFFIX).map(
        lambda t: PurePosixPath(*t[0], t[1] + t[2]).as_posix()
    ),
    min_size=1,
    max_size=25,
    unique=True,
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tree=_TREE)
def test_plan_over_random_trees(tree: list[str], tmp_path: Path) -> None:
    # A file and a folder may not share a path on the disk either: drop the files that would be a folder.
    folders = {PurePosixPath(n).parents[k].as_posix() for n in tree for k in range(len(PurePosixPath(n).parts) - 1)}
    names = sorted(n for n in tree if n not in folders)
    if not names:
        return
    inputs = [tmp_path / n for n in names]
    out = tmp_path / "out"
    plan = outplan.plan_outputs(inputs, tmp_path, out)
    assert list(plan) == inputs  # one output per input, in input order
    outs = list(plan.values())
    assert outplan.overlapping([str(o) for o in outs]) is None  # none equal to or inside another, even folded
    for i, o in plan.items():
        assert o.is_relative_to(out)
        rel_in, rel_out = i.relative_to(tmp_path), o.relative_to(out)
        assert len(rel_in.parts) == len(rel_out.parts)  # the tree is mirrored level by level
    assert plan == outplan.plan_outputs(inputs, tmp_path, out)  # deterministic


@pytest.mark.parametrize("order", [0, 1])
def test_a_folder_never_takes_an_inputs_plain_name_away_in_either_order(tmp_path: Path, order: int) -> None:
    inputs = [tmp_path / "a.csv", tmp_path / "a" / "b.csv"]
    if order:
        inputs.reverse()
    plan = outplan.plan_outputs(inputs, tmp_path, tmp_path / "out")
    assert plan[tmp_path / "a/b.csv"] == tmp_path / "out/a/b"
    assert plan[tmp_path / "a.csv"] == tmp_path / "out/a_csv"


_SMALL = {}


def _small_csv() -> bytes:
    if "data" not in _SMALL:
        import tempfile

        with tempfile.TemporaryDirectory() as d:
            write_csv(experiment1_demo(duration=2.0, rate=50.0, seed=4), Path(d) / "s.csv")
            _SMALL["data"] = (Path(d) / "s.csv").read_bytes()
    return _SMALL["data"]


_DISK_TREE = st.lists(
    st.tuples(
        st.lists(st.sampled_from(["a", "A", "b", "é", "a_csv"]), max_size=2).map(tuple),
        st.sampled_from(["a", "A", "b"]),
    ),
    min_size=1,
    max_size=6,
    unique=True,
)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tree=_DISK_TREE)
def test_batch_over_random_trees_on_disk(
    tree: list[tuple[list[str], str]], tmp_path_factory: pytest.TempPathFactory
) -> None:
    """A real batch over a random tree of files and folders sharing stems: one complete output per input, none
    inside another."""
    base = tmp_path_factory.mktemp("tree")
    src, out = base / "in", base / "out"
    files = []
    for dirs, stem in tree:
        folder = src.joinpath(*dirs)
        path = folder / f"{stem}.csv"
        if any(p.is_file() for p in [folder, *folder.parents] if p != src and p.is_relative_to(src)):
            continue  # a file already holds that name: on a disk a name is a file or a folder, not both
        folder.mkdir(parents=True, exist_ok=True)
        if path.exists():
            continue
        path.write_bytes(_small_csv())
        files.append(path)
    if not files:
        return
    assert cli.main(["batch", str(src), "--out", str(out), "-q", "-j", "1", "-e", "spline-json", "--no-report"]) == 0
    made = {m.parent: json.loads(m.read_text())["input"]["path"] for m in out.rglob("manifest.json")}
    assert sorted(Path(p).resolve() for p in made.values()) == sorted(f.resolve() for f in files)
    assert outplan.overlapping([str(d) for d in made]) is None
