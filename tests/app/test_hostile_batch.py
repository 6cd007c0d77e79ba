"""A hostile inbox for batch: FIFOs, /dev/zero, symlinks out, name collisions, symlink loops, a killed batch
parent, a time limit, Dask clusters (a relative folder, TLS).

Every subprocess runs under a timeout, so a hang is a failure, never a stuck test run.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from emgpost.app import batch
from emgpost.jobs import inputs
from emgpost.testing.bagfixtures import write_demo
from emgpost.testing.synth import experiment1_demo

from ..conftest import short_csv
from ..hostile_figures import FIGURES
from .hostile import SECRET, alive, children, leaks, long_csv, run, secret, wait_for
from .inboxes import CLI, complete

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="FIFOs, /dev/zero and prctl: Linux")

# ------------------------------------------------------------------ the helpers


def test_inputs_refuse_without_opening(tmp_path: Path) -> None:
    d = tmp_path / "in"
    d.mkdir()
    os.mkfifo(d / "f.csv")
    os.symlink("/dev/zero", d / "zero.csv")
    os.symlink(secret(tmp_path), d / "out.csv")
    short_csv(d / "a.csv", 1)
    os.symlink("a.csv", d / "alias.csv")
    assert "FIFO" in inputs.refusal(d / "f.csv")
    assert "symlink" in inputs.refusal(d / "zero.csv", d, follow_inside=True)
    assert "leading out" in inputs.refusal(d / "out.csv", d, follow_inside=True)
    assert (
        inputs.refusal(d / "alias.csv", d, follow_inside=True) is None and inputs.refusal(d / "alias.csv") is not None
    )
    with pytest.raises(OSError):
        inputs.open_regular(d / "f.csv")  # O_NONBLOCK: returns at once instead of waiting for a writer
    assert inputs.sha256_of(d / "a.csv") == batch.manifest.sha256_of(d / "a.csv")
    # structurally complete inputs only
    (d / "half.csv").write_text("t,x\n0,1\n0.1,")
    assert "newline" in inputs.incomplete(d / "half.csv") and inputs.incomplete(d / "a.csv") is None
    demo = experiment1_demo(duration=2.0, rate=50.0, seed=2)
    write_demo(demo, d / "m.mcap", "mcap-json")
    write_demo(demo, d / "r.bag", "ros1")
    write_demo(demo, d / "bag2", "ros2-sqlite3")
    assert (
        inputs.incomplete(d / "m.mcap") is None
        and inputs.incomplete(d / "r.bag") is None
        and inputs.incomplete(d / "bag2") is None
    )
    (d / "m2.mcap").write_bytes((d / "m.mcap").read_bytes()[:-20])
    assert "footer" in inputs.incomplete(d / "m2.mcap")
    raw = bytearray((d / "r.bag").read_bytes())
    i = raw.index(b"index_pos=") + len(b"index_pos=")
    raw[i : i + 8] = bytes(8)
    (d / "r2.bag").write_bytes(raw)
    assert "index" in inputs.incomplete(d / "r2.bag")


# ------------------------------------------------------------------ batch


def test_batch_hostile_tree(tmp_path: Path) -> None:
    src, out = tmp_path / "in", tmp_path / "out"
    (src / "sub").mkdir(parents=True)
    short_csv(src / "a.csv", 1)
    short_csv(src / "a_csv.csv", 2)
    write_demo(experiment1_demo(duration=2.0, rate=50.0, seed=3), src / "a.mcap", "mcap-json")
    short_csv(src / "sub" / "b.csv", 4)
    os.symlink("..", src / "sub" / "loop")  # a symlink loop
    os.symlink(".", src / "self")
    os.symlink("a.csv", src / "alias.csv")  # the same real file twice
    os.mkfifo(src / "fifo.csv")
    os.symlink("/dev/zero", src / "zero.csv")
    os.symlink(secret(tmp_path), src / "outside.csv")
    valid = {"a.csv", "a_csv.csv", "a.mcap", "sub/b.csv"}

    # relative paths on purpose (the dask executor once failed every job of a relative folder)
    def batch_in_to_out() -> subprocess.CompletedProcess[str]:
        argv = [*CLI, "batch", "in", "--out", "out", "-j", "2", "--no-report"]
        return subprocess.run(argv, cwd=tmp_path, capture_output=True, check=False, text=True, timeout=120)

    r = batch_in_to_out()
    assert r.returncode == 1, r.stderr
    assert "4 converted, 0 current (skipped), 3 failed" in r.stdout, r.stdout
    for name in ("fifo.csv", "zero.csv", "outside.csv"):
        assert re.search(rf"^{re.escape(name)}\s+failed", r.stdout, re.MULTILINE)
        assert f"failed: in/{name}: Refused" in r.stderr
    outs = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert outs == ["a_csv", "a_csv-2", "a_mcap", "sub"] and complete(out / "sub" / "b")
    written = {batch.read_record(out / n)["input_name"] for n in outs if n != "sub"} | {"sub/b.csv"}
    assert written == valid  # one output folder per input, none lost
    FIGURES["lost"] += len(valid - written)
    assert not leaks(out) and SECRET not in r.stdout + r.stderr
    # a re-run converts nothing
    r = batch_in_to_out()
    assert "0 converted, 4 current (skipped), 3 failed" in r.stdout, r.stdout


def test_batch_into_its_own_folder_and_time_limit(tmp_path: Path) -> None:
    src = tmp_path / "in"
    src.mkdir()
    short_csv(src / "a.csv", 1)
    shutil.copy(long_csv(tmp_path), src / "long.csv")  # a job of several seconds
    # the paper's fixed λ makes the long demo's solve take seconds whatever the machine (the default μ is far quicker)
    limited = ["--no-report", "--timeout", "1", "--lambda", "1e-5", "-e", "spline-json,samples-csv"]
    r = run(["batch", str(src), "--out", str(src), *limited], 120)
    assert "1 converted, 0 current (skipped), 1 failed" in r.stdout, r.stdout + r.stderr
    assert "long.csv: JobTimeout" in r.stderr and complete(src / "a")
    assert not [
        p for p in src.iterdir() if p.name.startswith(".") and p.name.endswith(".job")
    ]  # the killed job's staging is gone
    r = run(["batch", str(src), "--out", str(src), *limited], 120)
    assert "0 converted, 1 current (skipped), 1 failed" in r.stdout, r.stdout  # its own outputs are not read back


def test_batch_workers_die_with_their_parent(tmp_path: Path) -> None:
    src = tmp_path / "in"
    src.mkdir()
    for k in range(2):
        shutil.copy(long_csv(tmp_path), src / f"long{k}.csv")
    proc = subprocess.Popen(
        [*CLI, "batch", str(src), "--out", str(tmp_path / "out"), "-j", "2", "--no-report"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for(lambda: len(list((tmp_path / "out").glob(".long*.job"))) >= 2, 60, "two jobs to be running")
        workers = children(proc.pid)
        assert len(workers) >= 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        wait_for(lambda: not any(alive(w) for w in workers), 10, "the workers to die with their parent")
    finally:
        if proc.poll() is None:
            proc.kill()


def test_batch_dask_relative_folder(tmp_path: Path) -> None:
    pytest.importorskip("dask.distributed")
    (tmp_path / "in").mkdir()
    short_csv(tmp_path / "in" / "k.csv", 40)
    r = subprocess.run(
        [*CLI, "batch", "in", "--out", "out", "--executor", "dask", "--no-report"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0 and "1 converted" in r.stdout, r.stdout + r.stderr
    assert complete(tmp_path / "out" / "k")


# ------------------------------------------------------------------ a Dask cluster over TLS

SCHEDULER = """
import sys
from distributed import LocalCluster
from distributed.security import Security
d = sys.argv[1]
pem, key = f"{d}/node.pem", f"{d}/node.key"
sec = Security(tls_ca_file=f"{d}/ca.pem", tls_scheduler_cert=pem, tls_scheduler_key=key, tls_worker_cert=pem, tls_worker_key=key,
               tls_client_cert=pem, tls_client_key=key, require_encryption=True)
cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tls", host="127.0.0.1", security=sec,
                       dashboard_address=":0")
print(cluster.scheduler_address, flush=True)
sys.stdin.read()
cluster.close()
"""


def _pki(d: Path) -> None:
    """A throwaway CA and one node certificate it signed (openssl), plus a CA that signed nothing here."""

    def ssl(args: str) -> None:
        subprocess.run(["openssl", *args.split()], cwd=d, capture_output=True, check=True, timeout=60)

    self_signed = "req -x509 -newkey rsa:2048 -nodes -days 1"
    ssl(f"{self_signed} -keyout ca.key -out ca.pem -subj /CN=emgpost-test-ca")
    ssl(f"{self_signed} -keyout other.key -out other.pem -subj /CN=other")
    ssl("req -newkey rsa:2048 -nodes -keyout node.key -out node.csr -subj /CN=localhost")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    ssl("x509 -req -in node.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out node.pem -days 1 -extfile san.ext")


def test_batch_dask_over_tls(tmp_path: Path) -> None:
    """batch --executor dask --address tls://… with --tls-* reaches a real TLS-only scheduler; a tls:// address without
    them, a CA that did not sign the scheduler, and TLS options without a dask address are clean exit-2 errors."""
    pytest.importorskip("dask.distributed")
    if not shutil.which("openssl"):
        pytest.skip("openssl is needed to make the test certificates")
    pki = tmp_path / "pki"
    pki.mkdir()
    _pki(pki)
    (tmp_path / "in").mkdir()
    short_csv(tmp_path / "in" / "t.csv", 41)
    base = ["batch", str(tmp_path / "in"), "--no-report"]

    def tls(ca: str, node: str) -> list[str]:
        """The TLS options: the CA that signed the scheduler, and this client's certificate and key."""
        return [
            "--tls-ca-file",
            str(pki / f"{ca}.pem"),
            "--tls-cert",
            str(pki / f"{node}.pem"),
            "--tls-key",
            str(pki / f"{node}.key"),
        ]

    r = run([*base, "--out", str(tmp_path / "o0"), "--tls-ca-file", str(pki / "ca.pem")], 60)
    assert r.returncode == 2 and "--executor dask with --address tls://" in r.stderr and "Traceback" not in r.stderr, (
        r.stderr
    )
    with subprocess.Popen(
        [sys.executable, "-c", SCHEDULER, str(pki)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    ) as sched:
        try:
            assert sched.stdout is not None
            address = sched.stdout.readline().strip()
            assert address.startswith("tls://"), address
            dask = ["--executor", "dask", "--address", address]
            r = run([*base, "--out", str(tmp_path / "o1"), *dask], 90)
            assert r.returncode == 2 and "needs --tls-ca-file" in r.stderr and "Traceback" not in r.stderr, r.stderr
            r = run(
                [*base, "--out", str(tmp_path / "o2"), *dask, *tls("other", "other")],
                120,
                env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "3s"},
            )  # the handshake fails; do not wait 30 s
            assert r.returncode == 2 and "could not connect" in r.stderr and "Traceback" not in r.stderr, r.stderr
            assert not (tmp_path / "o2" / "t").exists()
            r = run([*base, "--out", str(tmp_path / "o3"), *dask, *tls("ca", "node")], 120)
            assert r.returncode == 0 and "1 converted" in r.stdout, r.stdout + r.stderr
            assert complete(tmp_path / "o3" / "t")
        finally:
            if sched.stdin:
                sched.stdin.close()
            try:
                sched.wait(30)
            except subprocess.TimeoutExpired:
                sched.kill()
