"""Sampled trajectories (poses-csv, poses-json) at a controller rate, with the Panda limit check."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest

import emgpost_poses
from emgpost.errors import UsageError
from emgpost.jobs import pipeline, plugins

from ...conftest import EXAMPLE
from .programs import host_with, joint_trajectory


@pytest.fixture(scope="module")
def phost() -> plugins.Host:
    return host_with(emgpost_poses)


def run(
    host: plugins.Host, path: Path, out: Path, exporters: tuple[str, ...], **export_options: dict
) -> pipeline.JobResult:
    opts = pipeline.JobOptions(exporters=exporters, export_options=export_options)
    return pipeline.run(pipeline.Job(input=path, out=out, options=opts), host, progress=lambda _m: None)


def test_csv_and_json_at_1khz_agree_with_the_spline(phost: plugins.Host, oriented_csv: Path, tmp_path: Path) -> None:
    res = run(phost, oriented_csv, tmp_path / "o", ("poses-csv", "poses-json"), **{"*": {"limits": "panda"}})
    traj = res.trajectory
    text = (tmp_path / "o" / "oriented_poses.csv").read_text().splitlines()
    assert text[1].startswith("# units: t s; position m; quaternion x y z w")
    assert "taught" in text[2]
    header = text[4].split(",")
    assert header == ["t", "x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "ax", "ay", "az", "rho"]
    data = np.loadtxt(text[5:], delimiter=",")
    t = traj.times(1000.0)
    np.testing.assert_array_equal(data[:, 0], t)
    np.testing.assert_allclose(np.diff(t)[:-1], 1e-3, rtol=1e-9)
    np.testing.assert_array_equal(data[:, 1:4], traj.position(t))
    np.testing.assert_array_equal(data[:, 8:11], traj.velocity(t))
    np.testing.assert_array_equal(data[:, 11:14], traj.acceleration(t))
    fitted = traj.quaternion(t) if hasattr(traj, "quaternion") else None
    if fitted is not None:
        assert np.all(np.abs(np.einsum("ij,ij->i", data[:, 4:8], fitted)) > 1 - 1e-12)
    else:
        d = np.abs(traj.demo.t[None, :] - t[:, None])
        near = d.argmin(axis=1)
        later = np.minimum(near + 1, traj.demo.n - 1)  # a time halfway between two samples may take either
        later = np.where(np.isclose(d[np.arange(len(t)), later], d.min(axis=1), rtol=0, atol=1e-9), later, near)
        same = [np.abs(np.einsum("ij,ij->i", data[:, 4:8], traj.demo.quat[k])) > 1 - 1e-12 for k in (near, later)]
        assert np.all(same[0] | same[1])
    doc = json.loads((tmp_path / "o" / "oriented_poses.json").read_text())
    assert doc["format"] == "emgpost-poses/1" and doc["rate_hz"] == 1000.0 and doc["units"]["velocity"] == "m/s"
    np.testing.assert_array_equal(np.array(doc["position"]), data[:, 1:4])
    np.testing.assert_array_equal(np.array(doc["quaternion"]), data[:, 4:8])
    assert 0 < doc["peaks"]["speed"] < 1.7


def test_panda_limits_are_enforced_when_asked(phost: plugins.Host, tmp_path: Path) -> None:
    res = run(phost, EXAMPLE, tmp_path / "o", ("poses-json",))
    traj = res.trajectory
    law = {"law": None} if hasattr(traj, "law") else {}  # None: the demo-timing law of the new duration
    fast = dataclasses.replace(traj, t1=traj.t0 + 0.5, **law)  # the same path in half a second
    with pytest.raises(UsageError, match="speed .* exceeds the Panda limit 1.7") as err:  # the input's: exit 2
        emgpost_poses.PosesCsv().export(fast, tmp_path, {"limits": "panda"})
    assert err.value.exit_code == 2
    assert not list(tmp_path.glob("*_poses.csv"))
    doc = json.loads((tmp_path / "o" / "demo_small_poses.json").read_text())
    assert doc["quaternion"][0] == [1, 0, 0, 0] and "NOT TAUGHT" in doc["orientation"]


def test_joint_samples_and_bad_rate(tmp_path: Path) -> None:
    traj = joint_trajectory()
    (path,) = emgpost_poses.PosesCsv().export(traj, tmp_path, {"rate": 500})
    assert path.read_text().splitlines()[4].split(",")[:8] == [
        "t",
        "joint1",
        "joint2",
        "joint3",
        "joint4",
        "joint5",
        "joint6",
        "vjoint1",
    ]
    with pytest.raises(UsageError, match="rate must be a positive number"):
        emgpost_poses.PosesJson().export(traj, tmp_path, {"rate": 0})
    with pytest.raises(UsageError, match="Cartesian limits"):
        emgpost_poses.PosesJson().export(traj, tmp_path, {"limits": "panda"})


def test_csv_rows_are_the_bytes_savetxt_writes(
    phost: plugins.Host,
    oriented_csv: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the numpy formatter (emgpost.export.gformat, %.17g) in place of np.savetxt, in blocks of rows: the same file
    monkeypatch.setattr(emgpost_poses, "BLOCK", 997)
    res = run(phost, oriented_csv, tmp_path / "o", ("poses-csv",))
    written = (tmp_path / "o" / "oriented_poses.csv").read_bytes()
    s = emgpost_poses.sample(res.trajectory, {}, "poses-csv")
    table = np.hstack([s["t"][:, None], s["pos"], s["quat"], s["vel"], s["acc"], s["rho"][:, None]])
    buf = io.StringIO()
    np.savetxt(buf, table, delimiter=",", fmt="%.17g")
    body = buf.getvalue().encode()
    assert written.endswith(body) and written[: -len(body)].count(b"\n") == 5  # preamble and header, then the rows
    assert len(table) > 2 * 997 and len(table) % 997


def _json_dumps(exporter: emgpost_poses.PosesJson, traj: object, options: dict) -> bytes:
    """poses-json as it was written before emgpost.export.reprformat: json.dumps of the lists."""
    s = emgpost_poses.sample(traj, options, exporter.name)  # type: ignore[arg-type]
    doc, arrays = exporter.document(traj, options, s)  # type: ignore[arg-type]
    lists = {k: None if a is None else a.tolist() for k, a in arrays.items()}
    return (json.dumps(doc | lists) + "\n").encode()


def test_json_is_the_bytes_json_dumps_writes(
    phost: plugins.Host, oriented_csv: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from emgpost.export import reprformat

    res = run(phost, oriented_csv, tmp_path / "o", ("poses-json",))
    written = (tmp_path / "o" / "oriented_poses.json").read_bytes()
    exporter = emgpost_poses.PosesJson()
    assert written == _json_dumps(exporter, res.trajectory, {})
    monkeypatch.setattr(reprformat, "BLOCK", 1000)  # many blocks, the joint case (no quaternion), another rate
    traj = joint_trajectory()
    (path,) = exporter.export(traj, tmp_path, {"rate": 333, "frame_id": 'a "frame" \u00e9'})
    assert path.read_bytes() == _json_dumps(exporter, traj, {"rate": 333, "frame_id": 'a "frame" \u00e9'})
    assert json.loads(path.read_bytes())["quaternion"] is None
