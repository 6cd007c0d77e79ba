"""emgpost-fanuc's own tests, built on emgpost.testing (the pytest11 plugin emgpost installs)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from emgpost.app import cli
from emgpost.job import Job, JobOptions
from emgpost.jobs import pipeline
from emgpost.testing import MapperContract, ProgramExporterContract
from emgpost_fanuc import FanucLsExporter, ThreeLevelMapper


class TestFanucContract(ProgramExporterContract):
    exporter = FanucLsExporter()

    def parse_back(self, path: Path) -> object:
        """A .LS program reads back as a /POS point per motion line, first and last FINE."""
        if path.suffix == ".LS":
            pts, terms = parse_ls(path.read_text())
            assert len(pts) == len(terms) >= 2 and terms[0] == terms[-1] == "FINE", f"{path.name}: {len(pts)} points"
            return pts
        return super().parse_back(path)


class TestThreeLevelContract(MapperContract):
    mapper = ThreeLevelMapper()


def parse_ls(text: str) -> tuple[np.ndarray, list[str]]:
    """The /POS points (mm) and the motion terminations of the subset fanuc-ls writes."""
    xyz = re.findall(r"X =\s*(-?[\d.]+)\s+mm,\s*Y =\s*(-?[\d.]+)\s+mm,\s*Z =\s*(-?[\d.]+)\s+mm", text)
    terms = re.findall(r":\s+[JL] P\[\d+\] \S+ (FINE|CR\d+\.\d) ;", text)
    return np.array(xyz, dtype=float), terms


def test_plugin_is_listed_with_its_version(emgpost_host: Any) -> None:
    info = emgpost_host.registry.plugins["fanuc"]
    assert info.distribution == "emgpost-fanuc" and info.version == "0.1.0" and info.status == "loaded"
    assert emgpost_host.registry.origin[("exporter", "fanuc-ls")] == "fanuc"
    out = subprocess.run(
        [sys.executable, "-m", "emgpost.app.cli", "plugins"], capture_output=True, text=True, check=True
    ).stdout
    assert re.search(r"fanuc \(emgpost-fanuc\)\s+0\.1\.0\s+loaded\s+.*exporter:fanuc-ls", out)


def test_job_end_to_end(reference_demo_csv: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert (
        cli.main(
            [
                "run",
                str(reference_demo_csv),
                "-o",
                str(out),
                "--mapper",
                "three-level",
                "-c",
                "ball",
                "-e",
                "fanuc-ls,spline-json",
                "-q",
            ]
        )
        == 0
    )
    ls = next(out.glob("*.LS")).read_text()
    pts, terms = parse_ls(ls)
    assert terms[0] == "FINE" and terms[-1] == "FINE" and any(t.startswith("CR") for t in terms[1:-1])
    assert ls.startswith("/PROG") and "/POS" in ls and ls.rstrip().endswith("/END") and "units: mm, deg" in ls
    # the polyline through the via points stays within ρ (the ball) of the demonstration at every sample
    host = cli.host()
    res = pipeline.run(
        Job(
            input=reference_demo_csv,
            out=tmp_path / "again",
            options=JobOptions(mapper="three-level", constraints="ball", exporters=()),
        ),
        host,
        progress=lambda _m: None,
    )
    q, rho = res.trajectory.demo.q * 1000, res.trajectory.tolerance.rho * 1000
    seg_a, seg_b = pts[:-1], pts[1:]
    d = seg_b - seg_a
    rel = q[:, None, :] - seg_a[None]
    s = np.clip(np.einsum("nkd,kd->nk", rel, d) / np.maximum(np.einsum("kd,kd->k", d, d), 1e-12), 0, 1)
    dist = np.linalg.norm(rel - s[..., None] * d[None], axis=2).min(axis=1)
    assert np.all(dist <= rho + 1e-6)
    assert 5 < len(pts) < len(q) / 3  # it really reduced the path


def test_program_names_from_input_are_identifiers(reference_demo_csv: Path, tmp_path: Path) -> None:
    """A hostile file name or program option never reaches the program text or leaves the output folder."""
    import shutil

    import pytest

    from emgpost.errors import UsageError

    hostile = tmp_path / "x\n/MN ;\n  1:  J P[1] 100% FINE ;..\\evil.csv".replace("/", "")
    shutil.copy(reference_demo_csv, hostile)
    out = tmp_path / "o"
    assert cli.main(["run", str(hostile), "-o", str(out), "-c", "ball", "-e", "fanuc-ls", "-q"]) == 0
    (ls,) = out.glob("*.LS")
    assert ls.parent == out and re.fullmatch(r"[A-Z][A-Z0-9_]*\.LS", ls.name)
    text = ls.read_text()
    assert text.count("/MN") == 1 and all(" " <= ch <= "~" or ch in "\t\n" for ch in text)
    host = cli.host()
    res = pipeline.run(
        Job(input=reference_demo_csv, out=tmp_path / "p", options=JobOptions(constraints="ball", exporters=())),
        host,
        progress=lambda _m: None,
    )
    with pytest.raises(UsageError, match="option name must be a letter"):
        FanucLsExporter().export(res.trajectory, tmp_path, {"program": "../X"})
