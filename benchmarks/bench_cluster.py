"""Issue 12's target: 2048 LQR runs on 2 local Dask workers against 1, as whole commands.

Run: ``python benchmarks/bench_cluster.py [--points 2048] [--repeats 1]``

Both sides are the command ``dqlqr sweep paper --over time.step=0.001 --over
weights.r=log:1e-4:1:<points> -o <tmp>.csv`` with ``--workers 1`` (in this process, no Dask)
and ``--workers 2`` (a local cluster of two processes, its start-up and shutdown included),
BLAS on one thread, taking turns. The two results files must be equal, byte for byte.
Target: speed-up (1 worker / 2 workers) >= 1.6 on a 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench_sweep import dqlqr_command, time_command
from common import machine, med, row


def _spin(n: int) -> float:
    total = 0.0
    for i in range(n):
        total += i * 0.5
    return total


def machine_parallel_speedup(n: int = 20_000_000) -> float:
    """What two processes give on this machine at all: a pure-Python loop once, then twice in
    two processes at the same time (the ceiling of any 2-worker speed-up here)."""
    import multiprocessing
    import time

    start = time.perf_counter()
    _spin(n)
    one = time.perf_counter() - start
    start = time.perf_counter()
    with multiprocessing.Pool(2) as pool:
        pool.map(_spin, [n, n])
    return 2 * one / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()

    times: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        files = {n: Path(tmp) / f"w{n}.csv" for n in times}
        for _ in range(args.repeats):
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
                times[n].append(time_command(cmd))
        same = files[1].read_bytes() == files[2].read_bytes()
    speedup = med(times[1]) / med(times[2])
    print(machine())
    print(f"this machine's own 2-process speed-up (pure Python): {machine_parallel_speedup():.2f}")
    print(f"{args.points} LQR runs of 3000 steps, {args.repeats} rounds, BLAS 1 thread")
    print(row("dqlqr sweep --workers 1, whole command", med(times[1]), "s"))
    print(row("dqlqr sweep --workers 2 (local Dask cluster), whole command", med(times[2]), "s"))
    print(f"results files equal: {same}")
    verdict = "PASS" if speedup >= 1.6 else "FAIL"
    print(f"issue 12, 2 workers vs 1: speed-up {speedup:.2f} (target >= 1.6) {verdict}")


if __name__ == "__main__":
    main()
