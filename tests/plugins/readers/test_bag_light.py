"""rosbag2 MCAP bags opened without rosbags.rosbag2 (emgpost_ros.bag2, emgpost_ros.metayaml): what rosbags builds.

The light readers must hold the connections and chunk indexes rosbags' readers hold, read ``metadata.yaml`` as a
YAML loader does, and give anything they do not read to rosbags (which then reads it, or says what is wrong)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ruamel.yaml import YAML

import emgpost_ros.rosbag
from emgpost.testing import bagfixtures as bf
from emgpost.testing.synth import SyntheticDemo
from emgpost_ros import bag2, metayaml
from emgpost_ros.sources import mcap_profile

from .bags import CONFORMANCE, ROSBAGS, collected, needs_shared


def _yaml(text: str) -> Any:
    return YAML(typ="safe").load(text)


def _conn(c: Any) -> tuple[Any, ...]:
    return tuple(c)[:-1]  # all but the owner


def _rosbags_reader(path: Path) -> Any:
    from rosbags.rosbag2 import Reader

    r = Reader(path)
    r.open()
    return r


def _same_as_rosbags(light: bag2.LightReader, path: Path) -> None:
    ref = _rosbags_reader(path)
    try:
        assert [_conn(c) for c in light.connections] == [_conn(c) for c in ref.connections]
        ours = light.storage.storages if isinstance(light.storage, bag2.BagDirectory) else [light.storage]
        theirs = getattr(ref.storage, "storages", [ref.storage])
        assert len(ours) == len(theirs)
        for a, b in zip(ours, theirs, strict=True):
            assert [_conn(c) for c in a.connections] == [_conn(c) for c in b.connections]
            assert [tuple(x) for x in a.chunks] == [tuple(x) for x in b.chunks]
    finally:
        ref.close()
        light.close()


@needs_shared
def test_metadata_of_real_bags_reads_as_a_yaml_loader_reads_it() -> None:
    files = sorted(ROSBAGS.rglob("metadata.yaml"))
    assert len(files) >= 10
    for f in files:
        text = f.read_text()
        got = metayaml.load(text)
        assert got == _yaml(text), f
        for t in got["rosbag2_bagfile_information"]["topics_with_message_count"]:
            qos = t["topic_metadata"].get("offered_qos_profiles")
            if isinstance(qos, str) and qos:  # before version 9, YAML text inside the YAML
                assert metayaml.load(qos) == _yaml(qos) and len(metayaml.load(qos)) == 1


@pytest.mark.parametrize(
    "text",
    [
        'a: 1\nb:\n  - x: 2\n    y: ["q"]\n',  # a flow list with items
        "a: 1.5\n",  # a float
        "a: &x 1\nb: *x\n",  # an anchor
        "a: |\n  text\n",  # a block scalar
        "a: 1\na: 2\n",  # a duplicate key
        "a: 1 # note\n",  # a comment after a value
        "a:\n\t- 1\n",  # a tab
        "---\na: 1\n",  # a document marker
        'a: "x\\q"\n',  # an escape YAML has and this parser does not
        'a: "one\n\n  two"\n',  # a blank line inside a quoted scalar
        "a: 0x1F\n",  # an integer in another base
        "a: 010\n",  # a leading zero
        "a:\n  b: 1\n   c: 2\n",  # indentation that does not line up
    ],
)
def test_what_the_small_parser_does_not_read_it_declines(text: str) -> None:
    assert metayaml.load(text) is None


def test_the_subset_reads_as_a_yaml_loader_reads_it() -> None:
    text = (
        "top:\n  version: 9\n  empty_list: []\n  empty_map: {}\n  none: ~\n  also_none: null\n  nothing:\n"
        "  flag: false\n  quoted: ''\n  single: 'it''s'\n  neg: -3\n  path: /robot/pose\n"
        '  folded: "- history: 3\\n  depth:\\\n    \\ 0\n    and more"\n'
        "  hash:\n    RIHS01_abc\n  seq:\n  - a: 1\n    b:\n      c: x.y\n  - plain\n  inner:\n    - 1\n    - 2\n"
    )
    assert metayaml.load(text) == _yaml(text)


@needs_shared
def test_real_mcap_bags_open_light_as_rosbags_opens_them() -> None:
    folders = sorted(p.parent for p in ROSBAGS.rglob("metadata.yaml") if "/mcap/" in str(p))
    assert len(folders) >= 5
    for folder in folders:
        light = bag2.open_dir(folder)
        assert light is not None, folder  # every real MCAP bag here is the common case
        _same_as_rosbags(light, folder)
    files = [p for p in [*ROSBAGS.rglob("*.mcap"), *CONFORMANCE.rglob("*.mcap")] if mcap_profile(p) == "ros2"]
    opened = 0
    for f in files:
        if (light := bag2.open_file(f)) is not None:  # declined (no summary, no statistics...): rosbags reads it
            opened += 1
            _same_as_rosbags(light, f)
    assert opened >= 5


@needs_shared
def test_real_bags_read_the_same_light_and_with_rosbags(monkeypatch: pytest.MonkeyPatch) -> None:
    for folder in sorted(p.parent for p in ROSBAGS.rglob("metadata.yaml") if "/mcap/" in str(p)):
        light = collected(folder, True, monkeypatch)
        monkeypatch.setattr(emgpost_ros.rosbag, "_light", lambda mode, paths: None)
        assert collected(folder, True, monkeypatch) == light, folder
        monkeypatch.undo()


def _bag(tmp_path: Path, demo: SyntheticDemo, name: str = "bag") -> Path:
    return bf.write_demo(demo, tmp_path / name, "ros2-mcap", sigma_type="none")


def test_the_demo_bag_is_read_light(tmp_path: Path, demo: SyntheticDemo) -> None:
    path = _bag(tmp_path, demo)
    with emgpost_ros.rosbag.RosbagSource(path) as source:
        assert all(isinstance(r, bag2.LightReader) for r in source.readers)
        light = source.collect(sorted(source.topics()))
    assert set(light) == {"/robot/pose"} and light["/robot/pose"].log_ns.size == demo.t.size


def _rewrite(path: Path, old: str, new: str) -> None:
    meta = path / "metadata.yaml"
    text = meta.read_text()
    assert old in text
    meta.write_text(text.replace(old, new))


def test_a_metadata_version_it_does_not_know_goes_to_rosbags(tmp_path: Path, demo: SyntheticDemo) -> None:
    path = _bag(tmp_path, demo)
    light = bag2.open_dir(path)
    assert light is not None
    light.close()
    _rewrite(path, "version: 9", "version: 10")
    assert bag2.open_dir(path) is None
    with emgpost_ros.rosbag.RosbagSource(path) as source:  # rosbags refuses it; its storage file is read directly
        assert source.mode == "files" and len(source.notes) == 1
        assert "version 10 not supported" in source.notes[0] and "storage files directly" in source.notes[0]
        assert source.collect(["/robot/pose"])["/robot/pose"].log_ns.size == demo.t.size


def test_yaml_it_does_not_read_goes_to_rosbags_and_reads_the_same(tmp_path: Path, demo: SyntheticDemo) -> None:
    path = _bag(tmp_path, demo)
    ref = emgpost_ros.rosbag.RosbagReader().read(path, {})
    assert ref.t.size == demo.t.size
    _rewrite(path, "version: 9", "version: 9  # a comment this parser declines")
    assert bag2.open_dir(path) is None
    with emgpost_ros.rosbag.RosbagSource(path) as source:
        assert not any(isinstance(r, bag2.LightReader) for r in source.readers)
    got = emgpost_ros.rosbag.RosbagReader().read(path, {})
    np.testing.assert_array_equal(got.t, ref.t)
    np.testing.assert_array_equal(got.q, ref.q)


@pytest.mark.parametrize("where", [0.3, 0.6, 0.97, 0.995, 0.9999])
def test_a_damaged_file_reads_or_fails_as_with_rosbags(
    tmp_path: Path, demo: SyntheticDemo, monkeypatch: pytest.MonkeyPatch, where: float
) -> None:
    path = _bag(tmp_path, demo)
    storage = next(path.glob("*.mcap"))
    data = bytearray(storage.read_bytes())
    data[int(where * len(data))] ^= 0xFF  # a chunk's records, a message index, the summary
    storage.write_bytes(bytes(data))
    light = collected(path, True, monkeypatch)
    monkeypatch.setattr(emgpost_ros.rosbag, "_light", lambda mode, paths: None)
    assert collected(path, True, monkeypatch) == light
    if isinstance(light, str):
        assert light.startswith(str(path)) and "\n" not in light


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("compression_mode: ''", "compression_mode: ~"),  # rosbags: invalid metadata
        ("compression_mode: ''", "compression_mode: 'zstd'"),  # a compressed bag: rosbags' own reader
        ("storage_identifier: mcap", "storage_identifier: sqlite3"),
        ("serialization_format: cdr", "serialization_format: json"),
        ("  duration:\n    nanoseconds: ", "  duration: 5\n  old_duration:\n    nanoseconds: "),
        ("  message_count: ", "  messages: "),  # the bag's message count key missing
        ("relative_file_paths:\n  - ", "relative_file_paths:\n  - missing.mcap\n  - "),
        ("  version: 9", "  version: 9\n  snapshot_mode: true"),  # a key it does not know (rosbags reads the bag)
        ("      name: /robot/pose", "      name: /robot/pose\n      qos_hint: 3"),  # a topic key it does not know
    ],
)
def test_metadata_it_does_not_know_or_rosbags_refuses_goes_to_rosbags(
    tmp_path: Path, demo: SyntheticDemo, monkeypatch: pytest.MonkeyPatch, old: str, new: str
) -> None:
    path = _bag(tmp_path, demo)
    _rewrite(path, old, new)
    assert bag2.open_dir(path) is None
    light = collected(path, True, monkeypatch)
    monkeypatch.setattr(emgpost_ros.rosbag, "_light", lambda mode, paths: None)
    assert collected(path, True, monkeypatch) == light
