"""The CSV reader's documented format, beyond the error cases in test_bad_input.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emgpost_csv import CsvReader


def write(tmp_path: Path, header: str, rows: list[str]) -> Path:
    path = tmp_path / "d.csv"
    path.write_text("# a comment\n" + header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_column_order_extra_text_columns_and_out_of_range_sigma(tmp_path: Path) -> None:
    rows = [f"{s:.2f},{0.1 * i},{i / 10:.1f},label{i},0,1" for i, s in enumerate([-0.2, 0.3, 0.5, 1.4, 0.9])]
    demo = CsvReader().read(write(tmp_path, "sigma,x,t,note,y,z", rows), {})
    np.testing.assert_allclose(demo.t, [0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(demo.q[:, 0], [0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(demo.q[:, 2], 1.0)
    # Outside [0, 1] is unknown (NaN; the pipeline uses ρ_min there), never clipped.
    np.testing.assert_allclose(demo.sigma, [np.nan, 0.3, 0.5, np.nan, 0.9])
    assert demo.meta["ignored_columns"] == ["note"]
    assert [(iv["start_sample"], iv["reason"], iv["lines"]) for iv in demo.meta["sigma"]["unknown_intervals"]] == [
        (0, "out-of-range", [3, 3]),
        (3, "out-of-range", [6, 6]),
    ]
    assert demo.axes == ("x", "y", "z") and demo.kind == "cartesian"


def test_quaternion_columns(tmp_path: Path) -> None:
    rows = [f"{i / 10},0,0,{i / 100},0,0,{np.sin(i / 20):.12f},{np.cos(i / 20):.12f},0.5" for i in range(6)]
    demo = CsvReader().read(write(tmp_path, "t,x,y,z,qx,qy,qz,qw,sigma", rows), {})
    assert demo.quat is not None and demo.quat.shape == (6, 4)
    np.testing.assert_allclose(np.linalg.norm(demo.quat, axis=1), 1.0, atol=1e-9)


def test_utf8_bom_and_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "bom.csv"
    path.write_bytes("\ufefft,x,y,z,sigma\n\n0,0,0,0,0\n0.1,1,0,0,0\n\n0.2,2,0,0,0\n0.3,3,0,0,1\n".encode())
    demo = CsvReader().read(path, {})
    assert demo.n == 4 and demo.sigma[-1] == 1.0


@pytest.mark.parametrize("name,ok", [("a.csv", True), ("a.CSV", True), ("a.txt", False)])
def test_can_read(tmp_path: Path, name: str, ok: bool) -> None:
    path = tmp_path / name
    path.write_text("t,x,y,z,sigma\n")
    assert CsvReader().can_read(path) is ok
