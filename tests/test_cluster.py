"""Sweeps on Dask: a real ``dask scheduler`` and two ``dask worker`` processes on loopback, the
results file against the in-process one, a worker killed mid-sweep, a worker with another
dqlqr, a local cluster, and the messages without Dask."""

from __future__ import annotations

import ctypes
import os
import pickle
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from reference_motion import samples, write_csv

pytest.importorskip("distributed")

SHORT = '[robot]\nname = "comau_smart_six"\n[time]\nhorizon = 0.1\n'
GRID = ["--over", "weights.r=log:1e-3:1:32", "--over", "controller.kind=lqr,kff"]
GRID += ["--over", "controller.k=lin:2:64:32"]  # 32 LQR + 32 K+FF = 64 runs


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: Linux's prctl(2) option: the signal a process gets when the one that started it ends.
PR_SET_PDEATHSIG = 1
LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def die_with_the_test_run() -> None:
    """In a child process before it starts: SIGKILL from the kernel when this process (pytest
    or its xdist worker) ends, also killed outright, so that no scheduler, worker or sweep
    outlives an interrupted run (:meth:`Cluster.close` and the tests' ``finally`` are for every
    other ending)."""
    if LIBC is not None:
        LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def dqlqr(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "dqlqr_cli.app", *args]
    return subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout,
        preexec_fn=die_with_the_test_run,
    )  # fmt: skip


def processes_naming(text: str) -> list[int]:
    """Process ids whose command line contains ``text``."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmdline:
                out.append(int(entry.name))
    return out


class Cluster:
    """A scheduler and its workers as child processes (``--no-nanny``: a killed worker stays
    dead), all stopped by :meth:`close`, and by the kernel if this process dies first."""

    def __init__(self, tmp: Path, tls: list[str] | None = None) -> None:
        self.port = free_port()
        self.tls = tls or []
        self.address = f"{'tls' if tls else 'tcp'}://127.0.0.1:{self.port}"
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        args = ["scheduler", "--host", "127.0.0.1", "--port", str(self.port), *self.tls]
        self.spawn([*args, "--protocol", "tls"] if tls else args)

    def spawn(self, args: list[str], env: dict | None = None) -> subprocess.Popen:
        exe = Path(sys.executable).with_name("dask")
        proc = subprocess.Popen(
            [str(exe), *args, "--no-dashboard"],
            cwd=self.tmp,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # Ctrl-C is this process's to handle: close() stops them
            preexec_fn=die_with_the_test_run,
        )
        self.procs.append(proc)
        return proc

    def add_worker(self, env: dict | None = None) -> None:
        args = ["worker", self.address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1"]
        self.workers.append(self.spawn([*args, *self.tls], env=env))

    def close(self) -> None:
        """SIGTERM to every process group, SIGKILL to those still there after 20 s; each is
        waited for, whatever happened to the others."""
        for proc in self.procs:
            signal_group(proc, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                signal_group(proc, signal.SIGKILL)
                proc.wait(timeout=10)


def signal_group(proc: subprocess.Popen, sig: int) -> None:
    """``sig`` to the process group of ``proc`` (its session) if it is still running."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:  # it ended since poll()
            pass


@pytest.fixture()
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path)
    try:
        c.add_worker()
        c.add_worker()
        yield c
    finally:
        c.close()
        assert all(p.poll() is not None for p in c.procs)
        assert processes_naming(f"127.0.0.1:{c.port}") == []


@pytest.fixture()
def scenario(tmp_path: Path) -> Path:
    (tmp_path / "short.toml").write_text(SHORT)
    return tmp_path


def in_process(cwd: Path, batch_size: int, scenario: str = "short.toml") -> bytes:
    args = ["sweep", scenario, *GRID, "--workers", "1", "--batch-size", str(batch_size)]
    done = dqlqr([*args, "-o", "alone.csv", "-q", "--overwrite"], cwd)
    assert done.returncode == 0, done.stderr
    return (cwd / "alone.csv").read_bytes()


def test_a_sweep_on_a_scheduler_writes_the_in_process_file_also_when_a_worker_dies(
    scenario: Path, cluster: Cluster
) -> None:
    alone = in_process(scenario, 8)
    assert len(alone.splitlines()) == 65
    args = ["sweep", "short.toml", *GRID, "--scheduler", cluster.address, "-q"]
    done = dqlqr([*args, "--batch-size", "8", "-o", "d.csv"], scenario)
    assert done.returncode == 0, done.stderr
    assert (scenario / "d.csv").read_bytes() == alone

    # runs five times longer, in batches of one: the sweep lasts long enough to lose a worker
    (scenario / "long.toml").write_text(SHORT.replace("horizon = 0.1", "horizon = 0.5"))
    alone = in_process(scenario, 1, "long.toml")
    args[1] = "long.toml"
    cmd = [sys.executable, "-m", "dqlqr_cli.app", *args, "--batch-size", "1", "-o", "k.csv"]
    sweep = subprocess.Popen(
        cmd, cwd=scenario, stderr=subprocess.PIPE, text=True, preexec_fn=die_with_the_test_run
    )
    try:
        path, deadline = scenario / "k.csv", time.monotonic() + 120
        while time.monotonic() < deadline and sweep.poll() is None:
            if path.exists() and len(path.read_text().splitlines()) > 3:
                break
            time.sleep(0.01)
        assert sweep.poll() is None, "the sweep ended before a worker could be killed"
        victim = cluster.workers[0]
        os.killpg(victim.pid, signal.SIGKILL)
        victim.wait(timeout=10)
        _, err = sweep.communicate(timeout=180)
    finally:  # a failed assertion or Ctrl-C: the client goes too (the cluster's finaliser
        if sweep.poll() is None:  # stops the scheduler and workers)
            sweep.kill()
            sweep.wait(timeout=10)
    assert sweep.returncode == 0, err
    assert len(path.read_text().splitlines()) == 65
    assert path.read_bytes() == alone


def test_a_worker_with_another_dqlqr_fails_the_sweep_saying_so(scenario: Path) -> None:
    fake = scenario / "other"
    (fake / "dqlqr").mkdir(parents=True)
    (fake / "dqlqr" / "__init__.py").write_text('__version__ = "9.9.9"\n')
    c = Cluster(scenario)
    try:
        c.add_worker(env={**os.environ, "PYTHONPATH": str(fake)})
        done = dqlqr(
            ["sweep", "short.toml", *GRID, "--scheduler", c.address, "-o", "r.csv"], scenario
        )
    finally:
        c.close()
    assert done.returncode == 2
    assert "has dqlqr 9.9.9, this client dqlqr" in done.stderr
    assert "install the same dqlqr on every worker" in done.stderr
    assert not (scenario / "r.csv").exists()
    assert not (scenario / "r.csv.sweep.json").exists()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl for a certificate")
def test_a_tls_scheduler_with_the_certificates_and_without(scenario: Path) -> None:
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "key.pem"]
        + ["-out", "cert.pem", "-days", "1", "-subj", "/CN=localhost"]
        + ["-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost"],
        cwd=scenario,
        check=True,
        capture_output=True,
    )
    tls = ["--tls-ca-file", "cert.pem", "--tls-cert", "cert.pem", "--tls-key", "key.pem"]
    grid = ["--over", "weights.r=0.1,0.01,0.001,0.0001", "--batch-size", "1"]
    alone = dqlqr(["sweep", "short.toml", *grid, "--workers", "1", "-o", "a.csv"], scenario)
    assert alone.returncode == 0, alone.stderr
    c = Cluster(scenario, tls=tls)
    try:
        c.add_worker()
        args = ["sweep", "short.toml", *grid, "--scheduler", c.address]
        done = dqlqr([*args, *tls, "-o", "t.csv"], scenario)
        refused = dqlqr([*args, "-o", "n.csv"], scenario)
    finally:
        c.close()
    assert done.returncode == 0, done.stderr
    assert (scenario / "t.csv").read_bytes() == (scenario / "a.csv").read_bytes()
    assert refused.returncode == 2
    assert "a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key" in refused.stderr


def test_two_local_workers_write_the_in_process_file_and_leave_nothing_behind(
    scenario: Path,
) -> None:
    alone = in_process(scenario, 8)
    before = set(processes_naming("distributed"))
    args = ["sweep", "short.toml", *GRID, "--workers", "2", "--batch-size", "8"]
    done = dqlqr([*args, "-o", "w.csv", "-q"], scenario)
    assert done.returncode == 0, done.stderr
    assert (scenario / "w.csv").read_bytes() == alone
    assert set(processes_naming("distributed")) <= before


def test_one_worker_never_imports_dask_and_without_dask_more_say_how_to_install(
    scenario: Path,
) -> None:
    code = (
        "import sys, dqlqr\n"
        "dqlqr.sweep('short.toml', over={'weights.r': [0.1, 0.01]}, batch_size=1)\n"
        "assert 'distributed' not in sys.modules and 'dask' not in sys.modules\n"
        "sys.modules['distributed'] = None\n"  # as if Dask were not installed
        "from dqlqr_cli.app import main\n"
        "sys.argv = ['dqlqr', 'sweep', 'short.toml', '--over', 'weights.r=0.1,0.01', "
        "'--batch-size', '1', '--workers', '2', '-o', 'r.csv']\n"
        "main()\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=scenario, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2, done.stderr
    assert 'pip install "dqlqr[cluster]"' in done.stderr
    assert len(done.stderr.splitlines()) == 1


def test_a_batch_travels_as_data_and_runs_where_its_files_are_gone(tmp_path: Path) -> None:
    """A user's URDF and CSV are read by the client; a fresh process without them runs it."""
    import dqlqr
    from dqlqr.studies.axes import axes_from
    from dqlqr.studies.cluster import portable
    from dqlqr.studies.sweep import build_study, run_batch
    from dqlqr.trajectory import PaperTrajectory

    root = Path(__file__).resolve().parents[1]
    frame = dqlqr.load_robot("comau_smart_six").frame
    shutil.copy(root / "urdf" / "comau_smart_six.urdf", tmp_path / "arm.urdf")
    write_csv(tmp_path / "ref.csv", samples(PaperTrajectory(), 0.1))
    (tmp_path / "arm.toml").write_text(
        f'[robot]\nurdf = "arm.urdf"\nframe = "{frame}"\n'
        "q0 = [0.0, 0.0, -1.5707963267948966, 0.0, 1.5707963267948966, 0.0]\n"
        '[time]\nhorizon = 0.1\n[trajectory]\nkind = "csv"\npath = "ref.csv"\n'
    )
    over = {"weights.r": [0.1, 0.01], "controller.kind": ["lqr", "kff"]}
    study = build_study(tmp_path / "arm.toml", axes_from(over), starts=1, spread=0.1)
    (batch,) = study.batches(64)
    assert not batch.scenario.robot.builtin and len(batch.runs) == 6
    expected = run_batch(batch)
    assert all(r.status == "ok" for r in expected)
    recipe, fields, runs = portable(batch)
    assert "robot" not in fields and b"<robot" in recipe["urdf"]
    (tmp_path / "batch.pickle").write_bytes(pickle.dumps((recipe, fields, runs)))
    for name in ("arm.urdf", "ref.csv", "arm.toml"):
        (tmp_path / name).unlink()
    code = (
        "import pickle, sys\n"
        "from dqlqr.studies.cluster import run_portable\n"
        "out = run_portable(*pickle.loads(open(sys.argv[1], 'rb').read()))\n"
        "sys.stdout.buffer.write(pickle.dumps(out))\n"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "batch.pickle")],
        cwd=elsewhere,
        capture_output=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr.decode()
    assert pickle.loads(done.stdout) == expected


def test_the_local_cluster_runs_without_dasks_bookkeeping_and_closes_its_processes() -> None:
    import dask

    from dqlqr.studies.cluster import QUIET_CLUSTER, local_cluster

    def settings() -> dict:
        return {key: dask.config.get(key) for key in QUIET_CLUSTER}

    with local_cluster(2) as client:
        got = client.run(settings)
        pids = set(client.run(os.getpid).values())
        environ = client.run(
            lambda: [os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OPENBLAS_NUM_THREADS")]
        )
    # one BLAS thread, and glibc's malloc as in this process (not Dask's trim threshold)
    assert list(environ.values()) == [[os.environ.get("MALLOC_TRIM_THRESHOLD_"), "1"]] * 2
    assert list(got.values()) == [QUIET_CLUSTER, QUIET_CLUSTER]
    assert len(pids) == 2 and os.getpid() not in pids  # two processes of their own
    assert dask.config.get("distributed.worker.profile.enabled") is True  # restored here
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{pid}").exists() for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(Path(f"/proc/{pid}").exists() for pid in pids)


def test_the_results_file_is_the_plain_csv_of_its_rows_whatever_order_they_come_in(
    tmp_path: Path,
) -> None:
    """Rows encoded once each, against the csv module writing every row again: failures
    (no metric cells) first, then batches out of order, a metric column appearing late."""
    import csv
    import io

    from dqlqr.studies.axes import axes_from
    from dqlqr.studies.results import ResultRows
    from dqlqr.studies.sweep import RunResult, build_study

    study = build_study("paper", axes_from({"weights.r": "log:1e-4:1:12"}))
    rows = ResultRows(study, tmp_path / "r.csv")
    rows.open()
    arrivals = [[0, 1], [8, 9, 10, 11], [4, 5], [2, 3], [6, 7]]
    for n, runs in enumerate(arrivals):
        extra = {"late": 0.5} if n >= 3 else {}
        rows.add(
            RunResult(r, {}, "failed: it diverged, at t = 0.5")
            if n == 0
            else RunResult(r, {"error": 1 / (r + 3), **extra}, "ok")
            for r in runs
        )
        rows.write()
        plain = io.StringIO()
        writer = csv.writer(plain, lineterminator="\n")
        writer.writerow(rows.header())
        writer.writerows(rows.lines())
        assert (tmp_path / "r.csv").read_bytes() == plain.getvalue().encode("utf-8")
    assert rows.header()[-3:] == ["error", "late", "status"]
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 13
