"""The ROS 2 exporters' bulk writers give the bag that one ``Writer.write`` per message gives: the same rows of
the sqlite3 ``messages`` table (ids, topics, stamps, bytes) whichever way they went in, the same messages in MCAP."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore

import emgpost_ros2export
from emgpost.job import Job, JobOptions
from emgpost.jobs import pipeline, plugins
from emgpost_ros2export import bulk


@pytest.fixture(scope="module")
def series(
    host: plugins.Host, short_demo_csv: Path, tmp_path_factory: pytest.TempPathFactory
) -> emgpost_ros2export.Series:
    out = tmp_path_factory.mktemp("fit") / "o"
    opts = JobOptions(exporters=("spline-json",))
    res = pipeline.run(Job(input=short_demo_csv, out=out, options=opts), host, progress=lambda _m: None)
    return emgpost_ros2export.series(res.trajectory, {"start_time": 1234.5}, "test")


def write(folder: Path, s: emgpost_ros2export.Series, storage: str, how: str) -> Path:
    """The bag of ``s`` written as the exporter writes it, the rows through ``write_rows`` or one by one."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    bag = folder / f"{storage}-{how}"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(bag, version=8, storage_plugin=plugin) as w:
        bulk.tune(w)  # as the exporter sets a new bag up
        for topic, msgtype, raw in s.once:
            w.write(w.add_connection(topic, msgtype, typestore=ts), int(s.stamps[0]), raw)
        conns = [w.add_connection(topic, msgtype, typestore=ts) for topic, msgtype in s.topics]
        if how == "per-message":
            for i, stamp in enumerate(s.stamps.tolist()):
                for conn, p in zip(conns, s.payloads, strict=True):
                    w.write(conn, stamp, p[i].tobytes())
        else:
            assert bulk.write_rows(w, conns, s.stamps, s.payloads) == how
    return bag


def rows(bag: Path) -> list[tuple[int, int, int, bytes]]:
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        return db.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id").fetchall()


def messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([bag]) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


def test_sqlite_rows_are_those_of_one_insert_per_message(
    series: emgpost_ros2export.Series, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # chunks of a few samples, the last one partial, so every statement's first id and offsets are exercised
    monkeypatch.setattr(bulk, "SQLITE_CHUNK", 7 * sum(p.shape[1] for p in series.payloads) + 5)
    assert series.stamps.size % 7 and series.stamps.size > 100
    want = rows(write(tmp_path, series, "sqlite3", "per-message"))
    assert len(want) == len(series.once) + series.stamps.size * len(series.topics)
    assert rows(write(tmp_path, series, "sqlite3", "sqlite-select")) == want
    with sqlite3.connect(next((tmp_path / "sqlite3-sqlite-select").glob("*.db3"))) as db:
        assert db.execute("PRAGMA page_size").fetchone()[0] == 65536
    # a chunk that came out of sqlite in another order than the one written: written again with the ids given
    checked = bulk._in_order
    calls: list[int] = []

    def shuffled(*args: object) -> bool:
        calls.append(1)
        return len(calls) != 3 and checked(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(bulk, "_in_order", shuffled)
    assert rows(write(tmp_path / "again", series, "sqlite3", "sqlite-select")) == want
    assert len(calls) == 3 < series.stamps.size // 7  # the chunks after it are not checked
    monkeypatch.setattr(bulk, "_in_order", checked)
    monkeypatch.setattr(bulk, "_sqlite_select", lambda *_a: False)  # an sqlite without json_each
    assert rows(write(tmp_path, series, "sqlite3", "sqlite-executemany")) == want
    ties = [(r[2], r[0]) for r in want]
    assert ties == sorted(ties) and len({r[2] for r in want}) < len(want)  # equal stamps, ordered by id


def test_mcap_chunks_hold_the_messages_of_one_write_per_message(
    series: emgpost_ros2export.Series, tmp_path: Path
) -> None:
    want = messages(write(tmp_path, series, "mcap", "per-message"))
    assert messages(write(tmp_path, series, "mcap", "mcap-chunks")) == want
    assert len(want) == len(series.once) + series.stamps.size * len(series.topics)
    assert np.all(np.diff([t for _topic, t, _raw in want]) >= 0)


@pytest.mark.parametrize(
    "values",
    [
        [0],
        [5, 10, 0, 123],
        [1_700_000_000_000_000_000 + i * 1_000_000 for i in range(9)],
        [2**63 - 1, 1, 0],
        [10**18, 99],
    ],
)
def test_stamps_as_json_read_back(values: list[int]) -> None:
    # the stamps of a chunk go to sqlite as a JSON array, right-aligned: json_each reads back the same integers
    text = bulk._json_ints(np.array(values, dtype=np.int64))
    with sqlite3.connect(":memory:") as db:
        assert [r[0] for r in db.execute("SELECT value FROM json_each(?) ORDER BY key", (text,))] == values
    rng = np.random.default_rng(len(values))
    many = rng.integers(0, 10 ** rng.integers(1, 19), 5000)
    assert json.loads(bulk._json_ints(many)) == many.tolist()
    assert bulk._json_ints(np.array([-1, 2])) == "[-1, 2]"  # json.dumps' own
