"""CSV reader: one demonstration per file, one sample per line.

Format (``#`` lines are comments; the first other line is the header)::

    t,x,y,z,sigma              # required: t [s], x y z [m], sigma in [0, 1]
    t,x,y,z,qx,qy,qz,qw,sigma  # optional unit quaternion (x, y, z, w)

Columns may come in any order; extra columns are ignored and listed in the
manifest. Raw sEMG columns (``emg0``..) need the sEMG chain, which this
version does not have yet: give a ``sigma`` column instead.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from emgpost.errors import InputError
from emgpost.hookspecs import hookimpl
from emgpost.types import Demonstration, ReaderCapabilities

POSITION = ("x", "y", "z")
QUATERNION = ("qx", "qy", "qz", "qw")
MIN_SAMPLES = 4  # a cubic B-spline with N >= 3 needs N + 1 <= n + 1 samples


class CsvReader:
    """Reads ``t,x,y,z[,qx,qy,qz,qw],sigma`` CSV files (SI units)."""

    name = "csv"
    capabilities = ReaderCapabilities(
        suffixes=(".csv",),
        description="CSV with columns t [s], x y z [m], optional qx qy qz qw, sigma in [0, 1]",
    )

    def can_read(self, path: Path) -> bool:
        """True for ``*.csv`` files."""
        return path.is_file() and path.suffix.lower() == ".csv"

    def read(self, path: Path, options: Mapping[str, Any]) -> Demonstration:
        """Parse, validate and return the demonstration; errors name the line and column."""
        try:
            text = path.read_text(encoding="utf-8-sig")
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: cannot read as UTF-8 text ({exc})") from None
        lines = text.splitlines()
        header_at = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
        if header_at is None:
            raise InputError(f"{path}: no header line; expected columns t,x,y,z,sigma")
        header = [h.strip().lower() for h in lines[header_at].split(",")]
        col = {h: i for i, h in enumerate(header)}
        if len(col) != len(header):
            dup = sorted({h for h in header if header.count(h) > 1})
            raise InputError(f"{path}, line {header_at + 1}: duplicated column(s) {', '.join(dup)}")
        missing = [c for c in ("t", *POSITION) if c not in col]
        if missing:
            raise InputError(
                f"{path}, line {header_at + 1}: missing column(s) {', '.join(missing)}; "
                f"expected t [s], x y z [m] and sigma (found: {', '.join(header)})"
            )
        emg = [h for h in header if h.startswith("emg")]
        if "sigma" not in col:
            hint = (
                f"raw sEMG columns ({', '.join(emg)}) need the sEMG chain, which this version does not have yet; "
                if emg
                else ""
            )
            raise InputError(f"{path}, line {header_at + 1}: missing column sigma (stiffness in [0, 1]); {hint}add a sigma column")
        quat_cols = [c for c in QUATERNION if c in col]
        if quat_cols and len(quat_cols) != 4:
            raise InputError(f"{path}, line {header_at + 1}: quaternion needs all of qx,qy,qz,qw (found {', '.join(quat_cols)})")

        body = [(i + 1, ln) for i, ln in enumerate(lines[header_at + 1 :], start=header_at + 1) if ln.strip() and not ln.lstrip().startswith("#")]
        known = {"t", "sigma", *POSITION, *QUATERNION}
        data = self._parse(path, header, body, [i for i, h in enumerate(header) if h in known])
        line_no = np.array([ln for ln, _ in body])
        if len(body) < MIN_SAMPLES:
            raise InputError(f"{path}: {len(body)} data row(s); a cubic B-spline needs at least {MIN_SAMPLES} samples")
        bad = ~np.isfinite(data)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise InputError(
                f"{path}, line {line_no[r]}, column {header[c]!r}: value is {data[r, c]} "
                f"({int(bad.sum())} non-finite value(s) in all); remove or repair those rows"
            )
        t = data[:, col["t"]]
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0))
            what = "duplicated" if dt[k] == 0 else "decreasing"
            raise InputError(
                f"{path}, line {line_no[k + 1]}: {what} timestamp t = {float(t[k + 1])!r} after t = {float(t[k])!r} "
                f"on line {line_no[k]}; timestamps must strictly increase"
            )
        sigma = data[:, col["sigma"]]
        clipped = int(np.count_nonzero((sigma < 0) | (sigma > 1)))
        quat = data[:, [col[c] for c in QUATERNION]] if quat_cols else None
        if quat is not None:
            norm = np.linalg.norm(quat, axis=1)
            off = np.abs(norm - 1) > 1e-3
            if off.any():
                r = int(np.argmax(off))
                raise InputError(f"{path}, line {line_no[r]}: quaternion norm is {norm[r]:.6g}, expected 1")
        return Demonstration(
            t=t,
            q=data[:, [col[c] for c in POSITION]],
            axes=POSITION,
            kind="cartesian",
            quat=quat,
            sigma=np.clip(sigma, 0.0, 1.0),
            source=path,
            meta={
                "reader": self.name,
                "rows": len(body),
                "columns": header,
                "ignored_columns": [h for h in header if h not in known],
                "sigma_clipped_samples": clipped,
                "units": {"t": "s", "x": "m", "y": "m", "z": "m", "sigma": "1"},
            },
        )

    @staticmethod
    def _parse(path: Path, header: list[str], body: list[tuple[int, str]], used: list[int]) -> np.ndarray:
        """(rows, len(header)) floats; columns not in ``used`` are ignored (left 0)."""
        width = len(header)
        data = np.zeros((len(body), width))
        if not body:  # header only: loadtxt would warn "input contained no data"
            return data
        try:
            table = np.loadtxt(io.StringIO("\n".join(ln for _, ln in body)), delimiter=",", ndmin=2, usecols=used)
            if all(ln.count(",") == width - 1 for _, ln in body):
                data[:, used] = table
                return data
        except ValueError:
            pass
        # Slow path only to say exactly where the file is wrong.
        for line_no, ln in body:
            fields = ln.split(",")
            if len(fields) != width:
                raise InputError(f"{path}, line {line_no}: {len(fields)} field(s), the header has {width} ({','.join(header)})")
            for i in used:
                name, value = header[i], fields[i]
                try:
                    float(value)
                except ValueError:
                    raise InputError(f"{path}, line {line_no}, column {name!r}: {value.strip()!r} is not a number") from None
        raise InputError(f"{path}: could not parse the numeric table")


@hookimpl
def register_readers(register: Any) -> None:
    """Register the CSV reader."""
    register(CsvReader())
