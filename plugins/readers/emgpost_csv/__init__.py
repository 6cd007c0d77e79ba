"""CSV reader: one demonstration per file, one sample per line, SI units.

Pose file (``#`` lines are comments; the first other line is the header)::

    t,x,y,z,sigma                 # t [s], x y z [m], sigma in [0, 1] (empty/nan: unknown)
    t,x,y,z,qx,qy,qz,qw,sigma     # optional unit quaternion (x, y, z, w)
    t,x,y,z,emg0,...,emg7         # raw sEMG [mV] on the pose clock instead of sigma

Raw sEMG at its own rate goes in a second file ``t,emg0,...,emgK`` [s, mV]:
``<stem>.emg.csv`` beside the pose file is picked up automatically, or name
it with the reader option ``emg=PATH``. The MVC calibration recording (three
squeezes) is ``<stem>.mvc.csv`` or ``mvc=PATH`` in the same format. Option
``emg_scale`` multiplies the EMG values into millivolts (e.g. ADC codes).
An empty or ``nan`` EMG value is a lost sample: short runs are bridged, long
ones make σ unknown there (the tightest tolerance is used and the manifest
says where).
A ``sigma`` value that is empty, ``nan`` or outside [0, 1] is not clipped:
σ is unknown at that sample, the tolerance there is the tightest (ρ_min),
and the manifest's ``stiffness.unknown_intervals`` name the rows' times and
the reason (``inf`` is an error). The column is on the pose clock, so there
are no σ gaps to bridge. A file with neither a ``sigma`` column nor raw sEMG
(columns or companion file) runs with σ unknown at every sample: ρ_min
everywhere, ``stiffness.source: none`` in the manifest, and one note.
Columns may come in any order; extra columns are ignored and listed in the
manifest. Without a ``z`` column (and without a quaternion) ``t,x,y`` is a
planar demonstration (axes x, y), as a turtlesim bag is. The header line
says how fields are separated: ``,``, ``;``, tabs or runs of blanks (a
spreadsheet's ``sep=;`` first line too); a ``;`` or tab file with decimal
commas is refused with the fix, and so is a bag, MCAP, db3 or zip file named
``.csv``. A header that names a column otherwise (``time``, ``pos_x``,
``field.pose.position.x``, ``x [m]``) gets "rename 'pos_x' to 'x'" in the
error: the reader never guesses a column, or its unit. The reader option ``frame_id`` names the frame the positions are in
(``meta["frame_id"]``, for exporters that write one, e.g. ``ros2-mcap``); a
CSV has no clock, so there is no ``meta["t0_ns"]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from emgpost import hookimpl, lazy
from emgpost.errors import InputError, UsageError, close_names
from emgpost.types import Demonstration, EmgStream, FloatArray, ReaderCapabilities

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np

    from emgpost.contracts import Reader
    from emgpost.csvtable import Table
else:  # on first use: registration (`emgpost plugins`, `emgpost backends`) imports no numpy
    np = lazy.module("numpy")

POSITION = ("x", "y", "z")
QUATERNION = ("qx", "qy", "qz", "qw")
MIN_SAMPLES = 4  # a cubic B-spline with N >= 3 needs N + 1 <= n + 1 samples
OPTIONS = ("emg", "mvc", "emg_scale", "frame_id")


def _check_options(path: Path, options: Mapping[str, Any]) -> None:
    """Refuse an option the reader does not have, naming the close ones (and the bag readers' topics)."""
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        close = [c for k in unknown for c in close_names(k, OPTIONS)]
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        bags = any(k.endswith("_topic") for k in unknown)
        raise UsageError(
            f"{path}: csv reader: unknown reader option(s) {', '.join(unknown)}{hint}; valid: {', '.join(OPTIONS)}"
            + (" (topics are options of the rosbag and mcap readers; a CSV file has none)" if bags else "")
        )


def _pose_columns(path: Path, header: list[str], header_at: int) -> tuple[tuple[str, ...], list[str]]:
    """The position axes (x y z, or x y: planar) and the quaternion columns, all of them or none."""
    quat_cols = [c for c in QUATERNION if c in header]
    # x, y without z is a planar demonstration (like turtlesim's); a pose with a quaternion is 3-D
    axes = POSITION if "z" in header or quat_cols or "x" not in header or "y" not in header else POSITION[:2]
    missing = [c for c in ("t", *axes) if c not in header]
    if missing:
        raise InputError(
            f"{path}, line {header_at + 1}: missing column(s) {', '.join(missing)}; "
            f"expected t [s], x y z [m] (or x y) and sigma (found: {', '.join(header)}){_renames(missing, header)}"
        )
    if quat_cols and len(quat_cols) != 4:
        raise InputError(
            f"{path}, line {header_at + 1}: quaternion needs all of qx,qy,qz,qw (found {', '.join(quat_cols)})"
        )
    return axes, quat_cols


def _quaternions(path: Path, table: Table) -> FloatArray:
    """The qx qy qz qw columns, each row of norm 1 (to 1e-3), or the line that is not."""
    quat = np.column_stack([table.columns[c] for c in QUATERNION])
    norm = np.linalg.norm(quat, axis=1)
    off = np.abs(norm - 1) > 1e-3
    if off.any():
        r = int(np.argmax(off))
        raise InputError(f"{path}, line {table.line_no[r]}: quaternion norm is {norm[r]:.6g}, expected 1")
    return quat


def _sigma(table: Table) -> tuple[FloatArray, dict[str, Any]]:
    """σ per row, on the pose clock: NaN / empty and values outside [0, 1] are unknown (ρ_min), not clipped."""
    from emgpost.sigma import reader_meta, sigma_on_pose_clock

    on = sigma_on_pose_clock(table.columns["t"], table.columns["sigma"], None, what="sigma column")
    sigma_meta = reader_meta(on, "sigma column")
    for iv in sigma_meta["unknown_intervals"]:
        iv["lines"] = [int(table.line_no[iv["start_sample"]]), int(table.line_no[iv["end_sample"]])]
    return on.sigma, sigma_meta


class CsvReader:
    """Reads pose CSV files with a stiffness column or raw sEMG (SI units)."""

    name = "csv"
    capabilities = ReaderCapabilities(
        suffixes=(".csv",),
        reports=("bytes",),
        description="CSV: t [s], x y z [m], optional qx qy qz qw, sigma in [0, 1] or emg0.. [mV]; <stem>.emg.csv, <stem>.mvc.csv",
    )

    def can_read(self, path: Path) -> bool:
        """True for ``*.csv`` files."""
        return path.is_file() and path.suffix.lower() == ".csv"

    def read(self, path: Path, options: Mapping[str, Any]) -> Demonstration:
        """Parse, validate and return the demonstration; errors name the line and column."""
        # the readers' shared code, imported by a read: registering the reader (`emgpost plugins`) needs none of it
        from emgpost.companions import emg_columns, read_emg_file
        from emgpost.csvtable import read_header, read_table

        _check_options(path, options)
        scale = float(options.get("emg_scale", 1.0))
        frame = options.get("frame_id")
        if frame is not None and (not isinstance(frame, str) or not frame.strip() or not frame.isprintable()):
            raise UsageError(f"csv reader: frame_id must be a non-empty printable string, got {frame!r}")
        _not_a_recording(path)
        lines, header, header_at = read_header(path, "t,x,y,z,sigma")
        axes, quat_cols = _pose_columns(path, header, header_at)
        inline_emg = emg_columns(header)
        emg_path = self._companion(path, options.get("emg"), "emg")
        mvc_path = self._companion(path, options.get("mvc"), "mvc")
        has_sigma = "sigma" in header
        used = ["t", *axes, *quat_cols, *(["sigma"] if has_sigma else []), *inline_emg]
        nan_ok = (*(["sigma"] if has_sigma else []), *inline_emg)  # missing values: σ unknown / a lost EMG sample
        table = read_table(path, lines, header, header_at, used, empty_ok=nan_ok)
        if len(table) < MIN_SAMPLES:
            raise InputError(f"{path}: {len(table)} data row(s); a cubic B-spline needs at least {MIN_SAMPLES} samples")
        table.check_finite(nan_ok=nan_ok)
        table.check_increasing("t")
        cols = table.columns
        t = cols["t"]
        quat = _quaternions(path, table) if quat_cols else None
        sigma, sigma_meta = _sigma(table) if has_sigma else (None, None)
        emg = None
        if inline_emg:
            emg = EmgStream(
                t=t,
                x=np.column_stack([cols[c] for c in inline_emg]) * scale,
                channels=tuple(inline_emg),
                source=f"{path.name} columns",
            )
        elif emg_path is not None:
            emg = read_emg_file(emg_path, scale, "sEMG")
        mvc = read_emg_file(mvc_path, scale, "MVC calibration") if mvc_path is not None else None
        return Demonstration(
            t=t,
            q=np.column_stack([cols[c] for c in axes]),
            axes=axes,
            kind="cartesian",
            quat=quat,
            sigma=sigma,
            emg=emg,
            mvc=mvc,
            source=path,
            meta={
                "reader": self.name,
                "rows": len(table),
                "columns": header,
                "ignored_columns": [h for h in header if h not in used],
                **({"sigma": sigma_meta} if sigma_meta is not None else {}),
                "emg_file": str(emg_path) if emg_path else None,
                "mvc_file": str(mvc_path) if mvc_path else None,
                **({"notes": ["no z column: a planar demonstration in x, y"]} if len(axes) == 2 else {}),
                "units": {"t": "s", **dict.fromkeys(axes, "m"), "sigma": "1", "emg": f"mV (x {scale:g})"},
                **(
                    {"frame_id": frame.strip(), "frame_id_source": "reader option frame_id"}
                    if frame is not None
                    else {}
                ),
            },
        )

    @staticmethod
    def _companion(path: Path, given: object, kind: str) -> Path | None:
        """The ``emg=`` / ``mvc=`` file, or ``<stem>.<kind>.csv`` beside the input: always inside the input's folder."""
        from emgpost.companions import could_exist, inside_input_folder, option_file

        if given is not None:
            return option_file(path, given, kind)  # UsageError (exit 2) when it leaves the folder
        sibling = path.with_name(f"{path.stem}.{kind}.csv")
        if not could_exist(sibling) or not sibling.is_file():
            return None
        if not inside_input_folder(path, sibling):  # a symlink out of the folder is not a companion
            raise UsageError(
                f"{sibling.name}: the {kind} companion of {path.name} is a symlink to a file outside the "
                f"input's folder; copy the file in, or remove the link"
            )
        return sibling


# the first bytes of the files a recorder writes, and what the file then is
_MAGIC = (
    (b"#ROSBAG V2.0", "a ROS 1 bag", ".bag"),
    (b"\x89MCAP", "an MCAP file", ".mcap"),
    (b"SQLite format 3\x00", "an SQLite (rosbag2 .db3) file", ".db3"),
    (b"PK\x03\x04", "a zip archive (an .xlsx sheet?)", ".zip"),
)


def _not_a_recording(path: Path) -> None:
    """A bag, MCAP, db3 or zip file named .csv gets its name, not a decoding error."""
    try:
        with path.open("rb") as fh:
            head = fh.read(16)
    except OSError:
        return  # read_header says what is wrong with it
    for magic, what, suffix in _MAGIC:
        if head.startswith(magic):
            fix = (
                "save the sheet as CSV (t, x, y, z, sigma columns)"
                if suffix == ".zip"
                else f"rename it to {path.with_suffix(suffix).name} so the {'rosbag' if suffix != '.mcap' else 'mcap'} "
                "reader takes it"
            )
            raise InputError(f"{path}: this is {what}, not a CSV text file; {fix}")


# names other tools give the columns (a spreadsheet, a ROS CSV export, a logger); a hint, never read as such
_ALIASES = {
    "t": ("time", "timestamp", "stamp", "sec", "secs", "seconds", "time_s", "t_s", "%time", "elapsed"),
}


def _alias_of(name: str) -> str | None:
    """The column ``name`` most likely means (``pos_x``, ``position.x``, ``x_m``, ``time`` ...), if any."""
    base = name.strip().strip('"').lower()
    for unit in (" [m]", " [s]", "[m]", "[s]", " (m)", " (s)", "_m", "_s", "_mm", "_ms"):
        if base.endswith(unit) and len(base) > len(unit):
            base = base[: -len(unit)]
            break
    if base in ("t", *POSITION):  # the name was right but for its unit
        return base
    for col, names in _ALIASES.items():
        if base in names or base.split(".")[-1] in names:
            return col
    tokens = [tok for tok in base.replace(".", "_").replace(" ", "_").split("_") if tok]
    if (
        tokens
        and tokens[-1] in POSITION
        and all(tok in ("pos", "position", "p", "pose", "field", "tcp", "ee") for tok in tokens[:-1])
    ):
        return tokens[-1]
    if len(base) == 2 and base[0] == "p" and base[1] in POSITION:
        return base[1]
    return None


def _renames(missing: list[str], header: list[str]) -> str:
    """``; rename pos_x to x, ...`` for the missing columns a header names otherwise."""
    pairs = [(h, c) for h in header if h not in (*POSITION, "t") and (c := _alias_of(h)) in missing]
    return f"; rename {', '.join(f'{h!r} to {c!r}' for h, c in pairs)}" if pairs else ""


@hookimpl
def register_readers(register: Callable[[Reader], None]) -> None:
    """Register the CSV reader."""
    register(CsvReader())
