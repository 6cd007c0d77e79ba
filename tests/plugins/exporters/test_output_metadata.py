"""What an output says about itself reads as a person would write it: a rate of 100 Hz, a stop time of 19.99 s."""

from __future__ import annotations

import datetime as dt
import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from emgpost.app import cli

from ...conftest import EXAMPLE


def test_samples_meta_states_the_demonstrations_rate_as_written(tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "-q"]) == 0
    meta = json.loads((out / "samples.meta.json").read_text())
    assert meta["rate_hz"] == 100.0  # 1999 intervals over 19.99 s, not 100.00000000000001
    assert '"rate_hz": 100.0,' in (out / "samples.meta.json").read_text()


@pytest.mark.parametrize("epoch", [None, "1767225600"])
def test_fmu_states_its_stop_time_and_when_it_was_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, epoch: str | None
) -> None:
    if epoch is None:
        monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    else:
        monkeypatch.setenv("SOURCE_DATE_EPOCH", epoch)
    out = tmp_path / "o"
    before = dt.datetime.now(dt.UTC).replace(microsecond=0)
    assert cli.main(["run", str(EXAMPLE), "--out", str(out), "-q", "-e", "fmu2"]) == 0
    (fmu,) = out.glob("*.fmu")
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    assert root.find("DefaultExperiment").attrib["stopTime"] == "19.99"  # type: ignore[union-attr]
    made = dt.datetime.strptime(root.attrib["generationDateAndTime"], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=dt.UTC)
    if epoch is None:
        assert before <= made <= dt.datetime.now(dt.UTC)
    else:  # reproducible builds: the time the build says, so two FMUs of one input are byte-identical
        assert made == dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
