"""Sampled trajectories for streaming controllers: ``poses-csv`` and ``poses-json``.

Time, pose (metres and unit quaternion x, y, z, w), velocity, acceleration
and the tolerance ρ at ``rate`` Hz (default 1000, a Franka's control rate),
sampled from the fitted spline on the demonstration's own timing. The
orientation is the demonstration's quaternion at the nearest sample, or
constant (option ``orientation``, as for the robot programs; tool-down when
not taught, and the header says so). Joint demonstrations give joint
positions (rad) and no quaternion.

The header/JSON also give the largest speed, acceleration and jerk; with
``limits="panda"`` they are checked against the Franka Panda's Cartesian
translational limits (libfranka <= 0.8 datasheet: 1.7 m/s, 13 m/s²,
6500 m/s³; later libfranka versions and the FR3 differ, so check
``rate_limiting.h``) and an excess is an error naming the time.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import atomic, hookimpl, lazy
from emgpost import options as face
from emgpost.errors import ExportError, UsageError
from emgpost.export import escape, files
from emgpost.export import robot as common
from emgpost.types import ExporterCapabilities, ExportOption, FloatArray

if TYPE_CHECKING:  # annotations only: the trajectory machinery is imported by the job, not when exporters register
    from collections.abc import Callable, Iterable, Iterator

    import numpy as np

    from emgpost.contracts import Exporter
    from emgpost.trajectory import Trajectory
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

FORMAT = "emgpost-poses/1"
PANDA = {"speed": 1.7, "acceleration": 13.0, "jerk": 6500.0}  # m/s, m/s², m/s³ (translational)
MAX_RATE = common.MAX_RATE
MAX_FRAME = 256  # characters of the frame option (poses-json's "frame")
BLOCK = 65_536  # poses-csv rows formatted and written at a time
OPTIONS = (
    *common.program_declarations(64),
    ExportOption("rate", face.number(0.0, MAX_RATE, lo_open=True), "sample rate [Hz] (default 1000)"),
    ExportOption("limits", face.choice("panda"), "check the Franka Panda's Cartesian limits"),
    ExportOption("frame_id", face.text(MAX_FRAME, min_length=1), "frame named in poses-json (default base)"),
)


def sample(traj: Trajectory, options: Mapping[str, Any], who: str) -> dict[str, Any]:
    """Everything both formats write."""
    rate = options.get("rate", 1000.0)
    if rate is None:
        rate = 1000.0
    rate = common.sample_rate(rate, who)
    t = traj.times(float(rate))
    pos, vel, acc = traj.position(t), traj.velocity(t), traj.acceleration(t)
    u = common.u_of_t(traj, t)
    # with a time law the trajectory knows its jerk and the tolerance at each time; the demo timing is the fallback
    jerk = traj.jerk(t) if hasattr(traj, "jerk") else traj.spline(u, 3) / traj.duration**3
    rho = np.interp(u, traj.u, traj.tolerance.rho)
    quat: FloatArray | None = None
    note = "joint positions; no orientation"
    if traj.kind == "cartesian":
        common.require_cartesian(traj, who)
        opts = common.program_options(traj, options, who, max_name=64)
        quat, note = common.orientations_at_times(traj, t, opts)
    peaks = {
        "speed": float(np.linalg.norm(vel, axis=1).max()),
        "acceleration": float(np.linalg.norm(acc, axis=1).max()),
        "jerk": float(np.linalg.norm(jerk, axis=1).max()),
    }
    limits = options.get("limits")
    if limits not in (None, "panda"):
        raise UsageError(f"{who}: limits must be 'panda' or not given, got {limits!r}")
    if limits == "panda":
        if traj.kind != "cartesian":
            raise UsageError(f"{who}: limits=panda are Cartesian limits; this is a {traj.kind} demonstration")
        for key, series in (("speed", vel), ("acceleration", acc), ("jerk", jerk)):
            mag = np.linalg.norm(series, axis=1)
            if mag.max() > PANDA[key]:
                i = int(np.argmax(mag))
                raise UsageError(  # the demonstration's own speed against the limits the options ask for: exit 2
                    f"{who}: {traj.info.get('source', 'the input')}: the trajectory's {key} {mag[i]:.4g} exceeds the "
                    f"Panda limit {PANDA[key]:g} (SI) at t = {t[i]:.3f} s; "
                    "slow the playback down (--time-law constant-speed or time-optimal) or smooth more"
                )
    name = files.identifier(options.get("name"), what=who, max_len=64, default=str(traj.info.get("job", "emgpost")))
    return {
        "t": t,
        "pos": pos,
        "quat": quat,
        "vel": vel,
        "acc": acc,
        "rho": rho,
        "rate": float(rate),
        "note": note,
        "peaks": peaks,
        "name": name,
    }


def _capabilities(form: str) -> ExporterCapabilities:
    """What the poses exporter of ``form`` (CSV, JSON) declares."""
    return ExporterCapabilities(
        outputs=(f"<name>_poses.{form.lower()}",),
        axes=("x", "y", "z"),
        options=OPTIONS,
        description=f"time, pose (m, quaternion), velocity, acceleration, rho at 1 kHz ({form})",
    )


class _Poses:
    """What both exporters of the sampled poses share: they write ``<name>_poses.<suffix>``."""

    name = ""
    suffix = ""
    capabilities = ExporterCapabilities(outputs=())

    def write(self, out_dir: Path, name: str, pieces: Iterable[bytes | memoryview]) -> list[Path]:
        """Write ``pieces`` one after the other as ``out_dir / name`` (atomically): a 10 min file is never held whole
        as text."""
        files.check_free(out_dir, [name], self.name)
        path = out_dir / name
        try:
            with atomic.atomic_open(path, "wb") as fh:
                for piece in pieces:
                    fh.write(piece)
        except OSError as exc:
            raise ExportError(f"{self.name}: could not write {out_dir}: {exc.strerror or exc}") from exc
        return [path]


class PosesCsv(_Poses):
    """``<name>_poses.csv``."""

    name = "poses-csv"
    suffix = "csv"
    capabilities = _capabilities("CSV")

    def table(self, trajectory: Trajectory, s: dict[str, Any]) -> tuple[str, list[Any]]:
        """The CSV's commented preamble and header row, and the columns of its rows."""
        names = escape.axis_names(trajectory.axes)  # input text: column names are identifiers, the rest comments
        ax = names.names
        cols = [
            "t",
            *ax,
            *(["qx", "qy", "qz", "qw"] if s["quat"] is not None else []),
            *(f"v{a}" for a in ax),
            *(f"a{a}" for a in ax),
            "rho",
        ]
        u = trajectory.units
        buf = io.StringIO()
        preamble = [
            f"emgpost {trajectory.info.get('emgpost_version', 'unknown')} poses of {trajectory.info.get('source', '?')} at {s['rate']:g} Hz",
            f"units: t s; position {u}; quaternion x y z w; velocity {u}/s; acceleration {u}/s^2; rho {u}",
            str(s["note"]),
            "peaks: " + ", ".join(f"{k} {v:.6g}" for k, v in s["peaks"].items()) + f" ({u}/s, {u}/s^2, {u}/s^3)",
            *names.notes("column"),
        ]
        buf.writelines(escape.csv_comment(line) + "\n" for line in preamble)
        buf.write(",".join(map(escape.csv_cell, cols)) + "\n")
        parts = [
            s["t"][:, None],
            s["pos"],
            *([s["quat"]] if s["quat"] is not None else []),
            s["vel"],
            s["acc"],
            s["rho"][:, None],
        ]
        return buf.getvalue(), parts

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write ``<name>_poses.csv``, streamed."""
        from emgpost.export.gformat import format_table  # its tables cost a few ms: not at plugin load

        files.check_out_dir(out_dir, self.name)
        s = sample(trajectory, options, self.name)
        head, parts = self.table(trajectory, s)

        def pieces() -> Iterator[bytes]:
            yield head.encode("utf-8", errors="replace")  # as atomic.write_text would
            # %.17g of every value (each float64 exactly), the bytes Python's % operator writes, formatted in numpy, in
            # blocks of rows
            for i in range(0, len(s["t"]), BLOCK):
                yield format_table(np.hstack([p[i : i + BLOCK] for p in parts]), 17)

        return self.write(out_dir, f"{s['name']}_poses.csv", pieces())


class PosesJson(_Poses):
    """``<name>_poses.json``."""

    name = "poses-json"
    suffix = "json"
    capabilities = _capabilities("JSON")

    def export(self, trajectory: Trajectory, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        """Write ``<name>_poses.json``, streamed."""
        files.check_out_dir(out_dir, self.name)
        s = sample(trajectory, options, self.name)
        return self.write(out_dir, f"{s['name']}_poses.json", _json_pieces(*self.document(trajectory, options, s)))

    def document(
        self, trajectory: Trajectory, options: Mapping[str, Any], s: dict[str, Any]
    ) -> tuple[dict[str, Any], dict[str, FloatArray | None]]:
        """The JSON document (``FORMAT``), the frame from the option ``frame_id``: its members, then its sampled
        arrays (the last members)."""
        u = trajectory.units
        frame = options.get("frame_id", "base")
        if not (isinstance(frame, str) and 0 < len(frame) <= MAX_FRAME):
            raise UsageError(f"{self.name}: frame_id must be a string of 1 to {MAX_FRAME} characters, got {frame!r}")
        doc = {
            "format": FORMAT,
            "source": trajectory.info.get("source"),
            "emgpost_version": trajectory.info.get("emgpost_version"),
            "kind": trajectory.kind,
            "axes": list(trajectory.axes),
            "frame": frame,
            "rate_hz": s["rate"],
            "sample_period_s": 1.0 / s["rate"],
            "orientation": s["note"],
            "units": {
                "t": "s",
                "position": u,
                "quaternion": "x y z w",
                "velocity": f"{u}/s",
                "acceleration": f"{u}/s^2",
                "rho": u,
            },
            "peaks": s["peaks"],
        }
        arrays = {
            "t": s["t"],
            "position": s["pos"],
            "quaternion": s["quat"],
            "velocity": s["vel"],
            "acceleration": s["acc"],
            "rho": s["rho"],
        }
        return doc, arrays


def _json_pieces(doc: dict[str, Any], arrays: dict[str, FloatArray | None]) -> Iterator[bytes | memoryview]:
    """``json.dumps(doc | {k: a.tolist() for k, a in arrays.items()}) + "\\n"`` in pieces, the arrays' floats written
    by :mod:`emgpost.export.reprformat` (the same bytes, in numpy)."""
    from emgpost.export import reprformat  # its tables cost a few ms: not at plugin load

    yield json.dumps(doc)[:-1].encode()  # ASCII (ensure_ascii); without its closing brace
    for key, a in arrays.items():
        yield b", " + json.dumps(key).encode() + b": "
        yield from (b"null",) if a is None else reprformat.chunks(a)
    yield b"}\n"


@hookimpl
def register_exporters(register: Callable[[Exporter], None]) -> None:
    """Register poses-csv and poses-json."""
    register(PosesCsv())
    register(PosesJson())
