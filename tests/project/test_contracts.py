"""The first-party plugins keep the contracts that emgpost.testing gives plugin authors.

One test class per registered object, built from the live registry, so a
plugin is held to its contract the day it is installed.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from emgpost.testing import ConstraintSetContract, ExporterContract, MapperContract, ReaderContract, SolverContract
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo, write_csv
from emgpost.types import Demonstration, ExporterCapabilities, ReaderCapabilities

from ..conftest import live_host


def _csv_sample(d: Path) -> Path:
    write_csv(experiment1_demo(duration=4.0, rate=100.0, seed=2), d / "demo.csv")
    return d / "demo.csv"


SAMPLES: dict[str, Callable[[Path], Path]] = {  # reader name -> how to write a valid input of its format
    "csv": _csv_sample,
    "rosbag": lambda d: write_demo(experiment1_demo(duration=4.0, rate=100.0, seed=2), d / "demo.bag", "ros1"),
    "mcap": lambda d: write_demo(experiment1_demo(duration=4.0, rate=100.0, seed=2), d / "demo.mcap", "mcap-json"),
}
CLOCKED = {"csv": False, "rosbag": True, "mcap": True}  # a CSV has no clock; bags stamp every message

_reg = live_host().registry
_obj: Any
for _name, _obj in sorted(_reg.readers.items()):
    if _name in SAMPLES:

        def _sample(self: object, tmp_path: Path, _make: Callable[[Path], Path] = SAMPLES[_name]) -> Path:
            return Path(_make(tmp_path))

        globals()[f"TestReader_{_name}"] = type(
            f"TestReader_{_name}",
            (ReaderContract,),
            {"reader": _obj, "clocked": CLOCKED.get(_name), "sample_input": pytest.fixture(_sample)},
        )
for _name, _obj in sorted(_reg.mappers.items()):
    globals()[f"TestMapper_{_name}"] = type(f"TestMapper_{_name}", (MapperContract,), {"mapper": _obj})
for _name, _obj in sorted(_reg.constraint_sets.items()):
    globals()[f"TestConstraintSet_{_name}"] = type(
        f"TestConstraintSet_{_name}", (ConstraintSetContract,), {"constraint_set": _obj}
    )
for _name, _obj in sorted(_reg.solvers.items()):
    globals()[f"TestSolver_{_name}"] = type(f"TestSolver_{_name}", (SolverContract,), {"solver": _obj})
for _name, _obj in sorted(_reg.exporters.items()):
    globals()[f"TestExporter_{_name.replace('-', '_')}"] = type(
        f"TestExporter_{_name}", (ExporterContract,), {"exporter": _obj}
    )


def test_every_registered_reader_has_a_sample() -> None:
    missing = sorted(set(_reg.readers) - set(SAMPLES))
    assert not missing, f"add a sample input for reader(s) {missing} so their contract runs"


# --------------------------------------------------------------------------- the contracts catch what they check


class _ProbeExporter:
    """Writes the files it is given and returns the names it is told (a broken exporter, on demand)."""

    def __init__(
        self, files: dict[str, bytes], returned: list[str] | None, outputs: tuple[str, ...], controller_path: bool
    ) -> None:
        self.name = "probe"
        self.capabilities = ExporterCapabilities(outputs=outputs, controller_path=controller_path)
        self.files, self.returned = files, returned

    def export(self, trajectory: Any, out_dir: Path, options: Mapping[str, Any]) -> list[Path]:
        for name, content in self.files.items():
            (out_dir / name).write_bytes(content)
        return [out_dir / n for n in (self.files if self.returned is None else self.returned)]


def _certificate(passed: bool, files: list[str], n: int) -> bytes:
    return json.dumps(
        {"exporter": "probe", "passed": passed, "files": files, "worst_margin": 1e-4, "samples_checked": n}
    ).encode()


def _exporter_contract(
    files: dict[str, bytes],
    returned: list[str] | None = None,
    outputs: tuple[str, ...] = ("*.json",),
    controller_path: bool = False,
) -> ExporterContract:
    probe = _ProbeExporter(files, returned, outputs, controller_path)
    return type("Probe", (ExporterContract,), {"exporter": probe})()  # type: ignore[no-any-return]


CAUGHT = {  # id -> (files, returned, outputs, the check that must fail, what it says)
    "bad-json": ({"a.json": b"{"}, None, ("*.json",), "test_files_parse_back", r"a\.json does not read back"),
    "ragged-csv": ({"a.csv": b"t,x\n1,2\n3\n"}, None, ("*.csv",), "test_files_parse_back", r"rows of \[1, 2\] cells"),
    "bad-yaml": ({"m.yaml": b"a: [1,\n"}, None, ("*.yaml",), "test_files_parse_back", r"m\.yaml does not read back"),
    "bad-mcap": (
        {"b.mcap": b"\x89MCAP0\r\nshort"},
        None,
        ("*.mcap",),
        "test_files_parse_back",
        r"b\.mcap does not read back",
    ),
    "not-returned": (
        {"a.json": b"{}", "b.json": b"{}"},
        ["a.json"],
        ("*.json",),
        "test_writes_whole_files_it_declares",
        r"written but not returned: \['b\.json'\]",
    ),
    "undeclared": (
        {"a.txt": b"x"},
        None,
        ("<name>.json",),
        "test_writes_whole_files_it_declares",
        r"\['a\.txt'\] match none of the declared outputs",
    ),
    "empty": ({"a.json": b""}, None, ("*.json",), "test_writes_whole_files_it_declares", r"is not a non-empty file"),
    "no-certificate": (
        {"p.src": b"x\n"},
        None,
        ("<name>.src", "<name>.probe.certificate.json"),
        "test_program_certificate_passed",
        r"one certificate",
    ),
}


@pytest.mark.parametrize("case", sorted(CAUGHT))
def test_exporter_contract_catches(case: str, reference_trajectory: Any, tmp_path: Path) -> None:
    files, returned, outputs, check, match = CAUGHT[case]
    contract = _exporter_contract(files, returned, outputs, controller_path=check == "test_program_certificate_passed")
    with pytest.raises(AssertionError, match=match):
        getattr(contract, check)(reference_trajectory, tmp_path)


def test_exporter_contract_certificate_must_pass(reference_trajectory: Any, tmp_path: Path) -> None:
    n = reference_trajectory.demo.n
    outputs = ("<name>.src", "<name>.probe.certificate.json")
    good = {"p.src": b"x\n", "p.probe.certificate.json": _certificate(True, ["p.src"], n)}
    for check in (
        "test_declares_itself",
        "test_writes_whole_files_it_declares",
        "test_files_parse_back",
        "test_program_certificate_passed",
    ):  # the control: a sound exporter passes every check
        out = tmp_path / check
        out.mkdir()
        method = getattr(_exporter_contract(good, outputs=outputs, controller_path=True), check)
        method() if check == "test_declares_itself" else method(reference_trajectory, out)
    failed = {"p.src": b"x\n", "p.probe.certificate.json": _certificate(False, ["p.src"], n)}
    with pytest.raises(AssertionError, match="passed"):
        _exporter_contract(failed, outputs=outputs, controller_path=True).test_program_certificate_passed(
            reference_trajectory, tmp_path
        )
    with pytest.raises(AssertionError, match="declares its certificate"):
        _exporter_contract(good, outputs=("<name>.src",), controller_path=True).test_declares_itself()


class _ProbeReader:
    """Returns a fixed demonstration with the σ and meta it is given."""

    name = "probe"
    capabilities = ReaderCapabilities(suffixes=(".probe",))

    def __init__(self, sigma: list[float], meta: dict[str, Any]) -> None:
        self.sigma, self.meta = sigma, meta

    def can_read(self, path: Path) -> bool:
        return path.suffix == ".probe"

    def read(self, path: Path, options: Mapping[str, Any]) -> Demonstration:
        t = np.arange(4.0)
        return Demonstration(
            t=t,
            q=np.c_[t, t, t] * 0.01,
            axes=("x", "y", "z"),
            sigma=np.array(self.sigma),
            source=path,
            meta=dict(self.meta),
        )


@pytest.mark.parametrize(
    ("sigma", "meta", "clocked", "check", "match"),
    [
        ([0.1, 0.2, 1.5, 0.3], {}, None, "test_reads_a_valid_demonstration", r"σ in \[0, 1\]"),
        ([0.1, 0.2, 0.3, 0.4], {}, True, "test_stamped_on_its_clock", r"records its first stamp"),
        ([0.1, 0.2, 0.3, 0.4], {"t0_ns": 1.7e18}, True, "test_stamped_on_its_clock", r"must be an int"),
        ([0.1, 0.2, 0.3, 0.4], {"t0_ns": -5}, None, "test_stamped_on_its_clock", r"not a stamp in ns"),
        ([0.1, 0.2, 0.3, 0.4], {"t0_ns": 0}, False, "test_stamped_on_its_clock", r"must not invent"),
    ],
    ids=["sigma-out-of-range", "clocked-unstamped", "float-stamp", "negative-stamp", "invented-stamp"],
)
def test_reader_contract_catches(
    sigma: list[float], meta: dict[str, Any], clocked: bool | None, check: str, match: str, tmp_path: Path
) -> None:
    contract = type("Probe", (ReaderContract,), {"reader": _ProbeReader(sigma, meta), "clocked": clocked})()
    (tmp_path / "in.probe").write_text("x")
    with pytest.raises(AssertionError, match=match):
        getattr(contract, check)(tmp_path / "in.probe")


def test_reader_contract_takes_unknown_sigma_and_a_stamp(tmp_path: Path) -> None:
    reader = _ProbeReader([0.1, float("nan"), 0.3, 1.0], {"t0_ns": 1_700_000_000_000_000_000})
    contract = type("Probe", (ReaderContract,), {"reader": reader, "clocked": True})()
    (tmp_path / "in.probe").write_text("x")
    contract.test_reads_a_valid_demonstration(tmp_path / "in.probe")
    contract.test_stamped_on_its_clock(tmp_path / "in.probe")


def test_exporter_contract_reads_a_rosbag2_folder_as_a_whole(reference_trajectory: Any, tmp_path: Path) -> None:
    """A ``metadata.yaml`` that parses as YAML but is no bag (no storage files) is caught."""
    contract = _exporter_contract(
        {"metadata.yaml": b"rosbag2_bagfile_information:\n  version: 8\n"}, outputs=("metadata.yaml",)
    )
    with pytest.raises(AssertionError, match=r"does not read back"):
        contract.test_files_parse_back(reference_trajectory, tmp_path)
