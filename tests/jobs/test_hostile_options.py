"""Hostile options.

* file-valued reader options (``emg=``, ``mvc=``) stay inside the input's folder
  and errors never quote a file that is not the input;
* job files choose no programs (``cc``, ``compiler``, ``exe``, ``command`` …);
* outputs honour the umask (0666 & ~umask), not mkstemp's 0600;
* every numeric option is bounded, sizes that depend on the input are
  estimated before they are allocated, and a MemoryError is a clean error.

Every refused run exits 2 (or 1 for MemoryError) with one ``Error:`` line
naming the option, no traceback, and no output directory.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from emgpost import atomic, companions
from emgpost.app import cli
from emgpost.errors import ConfigError, InputError, UsageError
from emgpost.jobs import config, pipeline

from ..conftest import circle_csv, cli_run

FAST = ["--constraints", "box", "--solver", "piqp", "-q"]
SECRET = "TOPSECRET-do-not-echo"


def _refused(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    extra: list[str],
    *names: str,
    rc_want: int = 2,
    src: Path | None = None,
) -> str:
    src = src or circle_csv(tmp_path)
    out = tmp_path / "out"
    rc, text = _run(capsys, ["run", str(src), "--out", str(out), *FAST, *extra])
    assert rc == rc_want, text
    assert text.startswith("Error: ") and "Traceback" not in text and "Internal error" not in text, text
    for name in names:
        assert name in text, text
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if ".staging" in p.name or p.name.endswith(".part")]
    return text


# ------------------------------------------------------------------ file-valued reader options


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A file outside the input's folder (the input lives in tmp_path/job)."""
    secret = tmp_path / "secret.csv"
    secret.write_text(f"{SECRET}:x:0:0:root\n{SECRET},1,2\n", encoding="utf-8")
    (tmp_path / "job").mkdir()
    return secret


@pytest.mark.parametrize("value", ["/etc/passwd", "../secret.csv", "{outside}", "sub/../../secret.csv"])
@pytest.mark.parametrize("key", ["emg", "mvc"])
def test_option_file_outside_the_input_folder_is_refused(
    key: str, value: str, outside: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = circle_csv(tmp_path / "job")
    value = value.format(outside=outside)
    text = _refused(
        capsys,
        tmp_path / "job",
        ["--reader-option", f"{key}={value}"],
        f"{key}=",
        "outside the input's folder",
        src=src,
    )
    assert SECRET not in text and "root:" not in text


@pytest.mark.parametrize(
    ("link", "target", "extra", "names", "quoted"),
    [
        # a file-valued reader option naming a symlink out
        (
            "link.emg.csv",
            "{outside}",
            ["--reader-option", "emg=link.emg.csv"],
            ["emg=", "outside the input's folder"],
            SECRET,
        ),
        ("passwd.csv", "/etc/passwd", ["--reader-option", "mvc=passwd.csv"], ["mvc="], "root:"),
        # a companion found by its name that is a symlink out
        ("demo.emg.csv", "{outside}", [], ["demo.emg.csv", "outside the input's folder"], SECRET),
    ],
    ids=["reader-option", "reader-option-to-passwd", "companion"],
)
def test_symlink_out_of_the_folder_is_refused(
    link: str,
    target: str,
    extra: list[str],
    names: list[str],
    quoted: str,
    outside: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    job = tmp_path / "job"
    src = circle_csv(job)
    (job / link).symlink_to(target.format(outside=outside))
    text = _refused(capsys, job, extra, *names, src=src)
    assert quoted not in text


def test_option_file_errors_do_not_quote_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = circle_csv(tmp_path)
    (tmp_path / "hdr.csv").write_text(f"{SECRET},also-{SECRET}\n1,2\n", encoding="utf-8")
    (tmp_path / "cell.csv").write_text("t,emg0\n0,1\n0.01," + SECRET + "\n0.02,3\n", encoding="utf-8")
    (tmp_path / "width.csv").write_text(
        "t,emg0\n0,1\n0.01,2,{SECRET}\n0.02,3\n".replace("{SECRET}", SECRET), encoding="utf-8"
    )
    (tmp_path / "dup.csv").write_text(f"t,emg0,{SECRET},{SECRET}\n0,1,2,3\n", encoding="utf-8")
    for name, what in (
        ("hdr.csv", "needs columns t"),
        ("cell.csv", "not a number"),
        ("width.csv", "field(s)"),
        ("dup.csv", "duplicated"),
    ):
        for key in ("emg", "mvc"):
            text = _refused(capsys, tmp_path, ["--reader-option", f"{key}={name}"], name, what, src=src)
            assert SECRET not in text, text


def test_option_file_inside_the_folder_still_works(tmp_path: Path) -> None:
    src = circle_csv(tmp_path)
    (tmp_path / "sub").mkdir()
    emg = tmp_path / "sub" / "e.csv"
    emg.write_text("t,emg0\n" + "".join(f"{i / 1000},{0.1}\n" for i in range(600)), encoding="utf-8")
    assert companions.option_file(src, "sub/e.csv", "emg") == emg.resolve()
    assert companions.option_file(src, str(emg), "emg") == emg.resolve()  # absolute, but inside
    assert companions.option_file(src, "sub/../sub/e.csv", "emg") == emg.resolve()
    with pytest.raises(InputError, match=r"the emg file .*nope\.csv given with --reader-option emg= does not exist"):
        companions.option_file(src, "nope.csv", "emg")
    with pytest.raises(UsageError, match=r"reader option mvc='/etc/passwd' names a file outside the input's folder"):
        companions.option_file(src, "/etc/passwd", "mvc")


# ------------------------------------------------------------------ job files choose no programs


@pytest.mark.parametrize(
    "doc, key",
    [
        ({"export_options": {"fmu": {"cc": "/bin/sh"}}}, "export_options.fmu.cc"),
        ({"export_options": {"*": {"compiler": "gcc"}}}, "export_options.*.compiler"),
        ({"reader_options": {"exe": "x"}}, "reader_options.exe"),
        ({"solver_options": {"command": "rm -rf /"}}, "solver_options.command"),
        ({"export_options": {"fmu": {"CC": "tcc"}}}, "export_options.fmu.CC"),
    ],
)
def test_job_files_name_no_executables(doc: dict, key: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\$CC") as exc:
        config.from_mapping(doc)
    assert repr(key) in str(exc.value)
    job = tmp_path / "job.toml"
    job.write_text('[export_options.fmu]\ncc = "/tmp/evil"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"key 'export_options\.fmu\.cc': a job file does not choose programs"):
        config.load(job)


@pytest.mark.parametrize(
    "doc, key",
    [
        ({"rate": 1e7}, "rate"),
        ({"facets": 200000}, "facets"),
        ({"safety": 1.0}, "safety"),
        ({"speed": 1e9}, "speed"),
        ({"n_start": 10**9}, "n_start"),
    ],
)
def test_job_file_bounds(doc: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"key '{key}': must be <="):
        config.from_mapping(doc)


# ------------------------------------------------------------------ umask


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(mask: int, mode: int, tmp_path: Path) -> None:
    code = textwrap.dedent(f"""
        import os, sys
        os.umask({mask:#o})
        from emgpost import atomic
        atomic.write_text(sys.argv[1] + "/a.txt", "x")
        atomic.write_bytes(sys.argv[1] + "/b.bin", b"x")
        d = atomic.mkdtemp(prefix=".d.", suffix=".x", dir=sys.argv[1])
        print(oct(os.stat(d).st_mode & 0o777))
    """)
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True)
    for name in ("a.txt", "b.bin"):
        assert (tmp_path / name).stat().st_mode & 0o777 == mode
    assert int(proc.stdout.strip(), 8) == 0o777 & ~mask


def test_a_run_writes_files_the_umask_allows(tmp_path: Path) -> None:
    src = circle_csv(tmp_path)
    code = "import os, sys; os.umask(0o022); from emgpost.app import cli; sys.exit(cli.main(sys.argv[1:]))"
    subprocess.run([sys.executable, "-c", code, "run", str(src), "--out", str(tmp_path / "out"), *FAST], check=True)
    files = [p for p in (tmp_path / "out").rglob("*") if p.is_file()]
    assert files
    for p in files:
        assert p.stat().st_mode & 0o777 == 0o644, p


def test_umask_is_read_without_changing_it() -> None:
    before = os.umask(0o027)
    try:
        assert atomic.read_umask() == 0o027
        assert os.umask(0o027) == 0o027  # still the process's umask
    finally:
        os.umask(before)


# ------------------------------------------------------------------ numeric bounds


@pytest.mark.parametrize(
    "extra, names",
    [
        (["--rate", "1e7"], ["--rate", "100000"]),
        (["--rate", "nan"], ["--rate", "finite"]),
        (["--rate", "-5"], ["--rate"]),
        (["--facets", "200000"], ["--facets", "4096"]),
        (["--facets", "2"], ["--facets"]),
        (["--n-start", "100"], ["--n-start", "number of samples (50)"]),
        (["--n-start", "2000000000"], ["--n-start"]),
        (["--n-ratio", "inf"], ["--n-ratio"]),
        (["--lambda", "1e300"], ["--lambda"]),
        (["--smoothing", "inf"], ["--smoothing"]),
        (["--rho-max", "1e9"], ["--rho-max"]),
        (["--speed", "inf"], ["--speed"]),
        (["--accel", "nan"], ["--accel"]),
        (["--accel", "0"], ["--accel"]),
        (["--vmax", "1e12"], ["--vmax"]),
        (["--amax", "0,1,1"], ["--amax"]),
        (["--axis-scale", "1,1,1e9", "--allow-loosen"], ["--axis-scale"]),
        (["--orientation-tol-deg", "0.1,1000"], ["--orientation-tol-deg"]),
        (["--joint-tol", "0.01,100"], ["--joint-tol"]),
        (["--program-share", "nan"], ["--program-share"]),
        (["--export-option", "samples-csv.rate=1e9"], ["samples-csv.rate"]),
    ],
)
def test_numeric_bounds(extra: list[str], names: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _refused(capsys, tmp_path, extra, *names)


def test_memory_estimate_refuses_before_allocating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("EMGPOST_MEMORY_LIMIT_GB", "0.001")  # 1 MB: the 0.49 s demo at 10 kHz needs 2.5 MB
    text = _refused(capsys, tmp_path, ["--rate", "1e4"], "--rate", "GB", "EMGPOST_MEMORY_LIMIT_GB", "at most")
    assert "would need about 0.00251 GB" in text
    text = _refused(capsys, tmp_path, ["--facets", "4096"], "--facets", "GB", "use at most")
    monkeypatch.setenv("EMGPOST_MEMORY_LIMIT_GB", "lots")
    _refused(capsys, tmp_path, [], "EMGPOST_MEMORY_LIMIT_GB")


def test_default_limit_allows_ordinary_jobs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = circle_csv(tmp_path)
    rc, text = _run(capsys, ["run", str(src), "--out", str(tmp_path / "out"), *FAST, "--rate", "1000"])
    assert rc == 0, text
    assert (tmp_path / "out" / "samples.csv").is_file()


def test_safety_bound_in_process(tmp_path: Path) -> None:
    host = cli.host()
    src = circle_csv(tmp_path)
    for bad in (1.0, math.inf, math.nan, -1.0):
        with pytest.raises(UsageError, match=r"safety"):
            pipeline.run(pipeline.Job(input=src, out=tmp_path / "o", options=pipeline.JobOptions(safety=bad)), host)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ MemoryError


def test_memory_error_is_a_clean_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(*_a: object, **_k: object) -> None:
        raise MemoryError

    monkeypatch.setattr(pipeline.sigma_stage, "compute", boom)
    text = _refused(capsys, tmp_path, [], "out of memory", "reduce --rate", rc_want=1)
    assert "Internal error" not in text and "MemoryError" not in text
    assert len(text.strip().splitlines()) == 1


def test_a_slow_time_law_is_estimated_too(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 50 samples at 100 Hz over ~0.06 m of path: at 1 nm/s the constant-speed trajectory lasts ~6e7 s.
    text = _refused(
        capsys,
        tmp_path,
        ["--time-law", "constant-speed", "--speed", "1e-9"],
        "--time-law constant-speed",
        "constant-speed trajectory (estimate)",
        "GB",
    )
    assert "--speed" in text
    text = _refused(
        capsys, tmp_path, ["--time-law", "constant-speed", "--speed", "1e-7", "--rate", "100"], "--rate", "at most"
    )


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str]:
    rc, out, err = cli_run(capsys, argv)
    return rc, out + err
