"""Target 3 of issue 6: all of ``dqlqr reproduce``'s computation against five DQ Robotics loops.

Run: ``python benchmarks/bench_reproduce.py [--repeats 5]``

Ours: ``paper.rows(paper.run(robot=robot, step=0.001, feedforward="current"))``, the computation
behind ``dqlqr reproduce --step 0.001 --feedforward current`` (the first, 1 ms reading) with no
plotting: three DQ-LQR plans (r = 0.1, 0.05, 0.001) and five closed loops of 3000 steps
(the three LQR, K and K+FF), then Table I's metrics; the robot model is loaded once, outside
the timing, as the peer's is built once. The peer: five DQ Robotics K+FF loops of 3000 steps as
a user writes them (reference from DQ objects each step, ``numpy.linalg.pinv``). BLAS on one
thread, the two taking turns over ``repeats`` rounds, medians. Target: ratio <= 0.1.

Then the same as whole processes (start-up, imports, model loading included): the command
``dqlqr reproduce --step 0.001 --feedforward current`` against a Python script that builds the
peer's COMAU and runs its five loops, each process in turn, ``OPENBLAS_NUM_THREADS=1``, medians.
Target: ratio <= 0.33.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from common import (
    THETA0,
    checked_peer,
    interleaved,
    machine,
    med,
    peer_kff_loop_dq_reference,
    pin_blas,
    row,
    verdict,
)
from dqlqr import paper
from dqlqr.robot import load_robot

GOLDEN = Path(__file__).resolve().parents[1] / "tests" / "data" / "reproduce_golden.json"

#: The peer's whole process: its COMAU built, five K+FF loops of 3000 steps of 1 ms.
PEER_SCRIPT = f"""
import sys
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
from common import THETA0, comau_dqrobotics, peer_kff_loop_dq_reference
peer = comau_dqrobotics()
for _ in range(5):
    peer_kff_loop_dq_reference(peer, THETA0, 3000, 0.001)
"""


def whole_processes(repeats: int) -> None:
    """``dqlqr reproduce`` (1 ms reading) against the peer script, as processes (docstring)."""
    dqlqr = shutil.which("dqlqr") or str(Path(sys.executable).parent / "dqlqr")
    commands = {
        "ours": [dqlqr, "reproduce", "--step", "0.001", "--feedforward", "current"],
        "peer": [sys.executable, "-c", PEER_SCRIPT],
    }
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(repeats):
        for name, cmd in commands.items():
            start = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)
            times[name].append(time.perf_counter() - start)
    ratio = med([a / b for a, b in zip(times["ours"], times["peer"], strict=True)])
    print(
        row("dqlqr reproduce --step 0.001 --feedforward current, process", med(times["ours"]), "s")
    )
    print(row("DQ Robotics: the five-loop script, process", med(times["peer"]), "s"))
    print(verdict(ratio, 0.33, "reproduce as a process vs the peer script's"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    with pin_blas():
        robot = load_robot("comau_smart_six")
        peer = checked_peer(robot)
        rows: list = []

        def ours() -> None:
            rows[:] = paper.rows(paper.run(robot=robot, step=paper.STEP_1MS, feedforward="current"))

        def five_peer_loops() -> None:
            for _ in range(5):
                peer_kff_loop_dq_reference(peer, THETA0, 3000, 0.001)

        times = interleaved({"ours": ours, "peer": five_peer_loops}, args.repeats)

    golden = json.loads(GOLDEN.read_text())["rows"]
    worst = max(
        abs(r[key] - g[key]) / abs(g[key])
        for r, g in zip(rows, golden, strict=True)
        for key in ("error", "velocity", "command_variation", "final_error", "peak_joint_speed")
    )
    ratio = med([a / b for a, b in zip(times["ours"], times["peer"], strict=True)])
    print(machine())
    print(f"Section IV, {args.repeats} rounds, BLAS 1 thread")
    print(row("dqlqr: 3 plans + 5 closed loops of 3000 steps + Table I", med(times["ours"]), "s"))
    print(row("DQ Robotics: 5 K+FF loops of 3000 steps", med(times["peer"]), "s"))
    print(f"Table I against the golden numbers: largest relative difference {worst:.1e}")
    print(verdict(ratio, 0.1, "target 3, reproduce vs five DQ Robotics loops"))
    whole_processes(max(3, args.repeats // 2))


if __name__ == "__main__":
    main()
