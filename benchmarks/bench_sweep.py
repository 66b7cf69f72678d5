"""Issue 11's speed target: a 256-point r sweep as a whole process against DQ Robotics loops.

Run: ``python benchmarks/bench_sweep.py [--repeats 3] [--peer-loops 3]``

Ours: the command ``dqlqr sweep paper --over time.step=0.001 --over weights.r=log:1e-4:1:256
--workers 1 -o <tmp>.csv`` as a whole process (interpreter start, imports, 256 DQ-LQR plans and
256 closed loops of 3000 steps, the results file), BLAS on one thread (environment variables
for the child). The peer: DQ Robotics K+FF loops of the same 3000 steps as a user writes them
(reference from DQ objects each step, ``numpy.linalg.pinv``), timed on ``--peer-loops`` loops
and scaled to 256. Target: ours / peer <= 1/20.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import (
    THETA0,
    check_peer_model,
    comau_dqrobotics,
    machine,
    med,
    peer_kff_loop_dq_reference,
    pin_blas,
    row,
    verdict,
)

ROOT = Path(__file__).resolve().parents[1]
ONE_THREAD = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


def dqlqr_command(*args: str) -> list[str]:
    """``dqlqr ARGS`` from this checkout, as a child process."""
    return [sys.executable, "-m", "dqlqr_cli.app", *args]


def child_env() -> dict[str, str]:
    """This checkout first on the path, BLAS on one thread."""
    path = os.pathsep.join([str(ROOT / "src"), str(ROOT / "cli"), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, **ONE_THREAD, "PYTHONPATH": path}


def time_command(cmd: list[str]) -> float:
    """Wall time of one whole command (it must succeed)."""
    start = time.perf_counter()
    subprocess.run(cmd, env=child_env(), check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--peer-loops", type=int, default=3)
    parser.add_argument("--points", type=int, default=256)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.csv"
        cmd = dqlqr_command(
            "sweep",
            "paper",
            "--over",
            "time.step=0.001",
            "--over",
            f"weights.r=log:1e-4:1:{args.points}",
            "--workers",
            "1",
            "-q",
            "--overwrite",
            "-o",
            str(out),
        )
        ours = [time_command(cmd) for _ in range(args.repeats)]
        rows = out.read_text().splitlines()
        assert len(rows) == args.points + 1 and all(r.endswith(",ok") for r in rows[1:])

    from dqlqr.robot import load_robot

    with pin_blas():
        peer = comau_dqrobotics()
        check_peer_model(peer, load_robot("comau_smart_six"))
        peer_times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            for _ in range(args.peer_loops):
                peer_kff_loop_dq_reference(peer, THETA0, 3000, 0.001)
            peer_times.append((time.perf_counter() - start) / args.peer_loops * args.points)

    print(machine())
    print(f"{args.points}-point r sweep, {args.repeats} rounds, BLAS 1 thread")
    print(row(f"dqlqr sweep ({args.points} plans + loops of 3000 steps), whole", med(ours), "s"))
    print(
        row(
            f"DQ Robotics: {args.points} K+FF loops (timed on {args.peer_loops}, scaled)",
            med(peer_times),
            "s",
        )
    )
    print(verdict(med(ours) / med(peer_times), 1 / 20, "issue 11, sweep vs DQ Robotics loops"))


if __name__ == "__main__":
    main()
