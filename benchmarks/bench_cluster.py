"""Issue 12's target: 2048 LQR runs on 2 local Dask workers against 1, as whole commands.

Run: ``python benchmarks/bench_cluster.py [--points 2048] [--repeats 1]``

Both sides are the command ``dqlqr sweep paper --over time.step=0.001 --over
weights.r=log:1e-4:1:<points> -o <tmp>.csv`` with ``--workers 1`` (in this process, no Dask)
and ``--workers 2`` (a local cluster of two processes, its start-up and shutdown included),
BLAS on one thread, taking turns. The two results files must be equal, byte for byte.
Target: speed-up (1 worker / 2 workers) >= 1.6 on a 2-core machine.

The machine is shared, so beside each command's wall time the script prints the CPU it used
(its whole process tree) and what the rest of the machine used meanwhile (``/proc/stat``:
the other users), and, in the same run, what two processes give on this machine at all: the
same work once alone, then twice at the same time in two processes, for a pure-Python loop, a
numpy loop of small batched products (the shape of our closed loop's work) and one batch of
this very sweep (64 runs, no Dask): the ceiling of any 2-worker speed-up here. Where the
2-worker sweep's own time goes: ``benchmarks/profile_cluster.py``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench_sweep import ONE_THREAD, dqlqr_command, time_command
from common import machine, med, row


class MachineCpu:
    """The machine's busy CPU seconds since construction (``/proc/stat``), to tell ours from
    the other users'."""

    def __init__(self) -> None:
        self.start = self._read()

    @staticmethod
    def _read() -> list[float]:
        with open("/proc/stat") as f:
            fields = f.readline().split()[1:]
        return [int(v) / 100.0 for v in fields]  # USER_HZ = 100 on Linux

    def others(self, ours: float) -> tuple[float, float]:
        """``(CPU seconds of the others, steal seconds)`` since construction, ``ours`` being
        what we used: user, nice, system, irq and softirq of all cores, minus ours."""
        now = [b - a for a, b in zip(self.start, self._read(), strict=True)]
        busy = now[0] + now[1] + now[2] + now[5] + now[6]
        return max(0.0, busy - ours), now[7]


def children_cpu() -> float:
    """CPU seconds of this process's finished children (and theirs)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def measure(cmd: list[str]) -> tuple[float, float, float]:
    """``(wall, our CPU, the others' CPU)`` seconds of one whole command."""
    cpu, load = children_cpu(), MachineCpu()
    wall = time_command(cmd)
    ours = children_cpu() - cpu
    return wall, ours, load.others(ours)[0]


# -------------------------------------------------------- what 2 processes give here


def spin(n: int = 20_000_000) -> None:
    """A pure-Python loop."""
    total = 0.0
    for i in range(n):
        total += i * 0.5


def numpy_loop(steps: int = 100_000) -> None:
    """Small batched products step by step, as the closed loop does: 64 runs of 8x8 blocks,
    each step's state stored in a (3000, 64, 8) trace."""
    import numpy as np

    rng = np.random.default_rng(0)
    a = rng.random((64, 8, 8)) / 8
    x = rng.random((64, 8, 1))
    trace = np.empty((3000, 64, 8))
    for k in range(steps):
        x = a @ x + 0.1
        x /= np.abs(x).max()
        trace[k % 3000] = x[..., 0]


_BATCH: list[Any] = []


def one_batch() -> None:
    """A batch of 64 runs of this sweep (the paper, 1 ms grid), no Dask."""
    from dqlqr.studies.sweep import run_batch

    if not _BATCH:
        from dqlqr.studies.axes import axes_from
        from dqlqr.studies.sweep import build_study

        over = {"time.step": [0.001], "weights.r": "log:1e-4:1:64"}
        _BATCH.extend(build_study("paper", axes_from(over)).batches(64))
        run_batch(_BATCH[0])  # warm: imports, the robot, first touch of the memory
    run_batch(_BATCH[0])


def _timed(job: Callable[[], None], ready: Any, go: Any, out: Any) -> None:
    import os

    os.environ.update(ONE_THREAD)
    if job is one_batch:  # its warm-up (imports, the robot, the memory) before the start line
        job()
    ready.wait()
    go.wait()
    start = time.perf_counter()
    job()
    out.put(time.perf_counter() - start)


def two_at_once(job: Callable[[], None]) -> float:
    """``job`` alone, then twice at once in two fresh processes, each started and warmed up
    before the ``alone`` run, then released together: 2 x alone / the slower of the two."""
    ctx = multiprocessing.get_context("spawn")
    ready, go, out = ctx.Barrier(3), ctx.Barrier(3), ctx.Queue()
    procs = [ctx.Process(target=_timed, args=(job, ready, go, out)) for _ in range(2)]
    for p in procs:
        p.start()
    if job is one_batch:
        job()
    ready.wait()  # the two are warm and waiting (no CPU): this process runs alone
    start = time.perf_counter()
    job()
    alone = time.perf_counter() - start
    go.wait()
    both = max(out.get(timeout=600) for _ in procs)
    for p in procs:
        p.join()
    return 2 * alone / both


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    import os

    os.environ.update(ONE_THREAD)
    times: dict[int, list[tuple[float, float, float]]] = {1: [], 2: []}
    ceilings: dict[str, list[float]] = {"pure Python": [], "numpy loop": [], "our batch": []}
    jobs = {"pure Python": spin, "numpy loop": numpy_loop, "our batch": one_batch}
    with tempfile.TemporaryDirectory() as tmp:
        files = {n: Path(tmp) / f"w{n}.csv" for n in times}
        for _ in range(args.repeats):
            for name, job in jobs.items():
                ceilings[name].append(two_at_once(job))
            for n in times:
                cmd = dqlqr_command(
                    "sweep",
                    "paper",
                    "--over",
                    "time.step=0.001",
                    "--over",
                    f"weights.r=log:1e-4:1:{args.points}",
                    "--workers",
                    str(n),
                    "-q",
                    "--overwrite",
                    "-o",
                    str(files[n]),
                )
                times[n].append(measure(cmd))
        same = files[1].read_bytes() == files[2].read_bytes()
    print(machine())
    print(f"{args.points} LQR runs of 3000 steps, {args.repeats} rounds, BLAS 1 thread")
    for name, values in ceilings.items():
        print(f"this machine's own 2-process speed-up, {name}: {med(values):.2f}")
    for n, label in ((1, "dqlqr sweep --workers 1"), (2, "dqlqr sweep --workers 2 (Dask)")):
        wall = med([t[0] for t in times[n]])
        cpu, others = med([t[1] for t in times[n]]), med([t[2] for t in times[n]])
        print(row(f"{label}, whole command", wall, "s"))
        print(f"    its CPU {cpu:.1f} s; the others' meanwhile {others:.1f} s", end="")
        print(f" ({others / wall:.2f} cores)")
    print(f"results files equal: {same}")
    speedup = med([t[0] for t in times[1]]) / med([t[0] for t in times[2]])
    verdict = "PASS" if speedup >= 1.6 else "FAIL"
    print(f"issue 12, 2 workers vs 1: speed-up {speedup:.2f} (target >= 1.6) {verdict}")


if __name__ == "__main__":
    main()
