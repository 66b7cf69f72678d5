"""Target 6 of issue 6: planning and simulation scale linearly and stay within 1 GiB.

Run: ``python benchmarks/bench_scale.py [--repeats 3] [--long 600]``

1. Cost linear in the number of steps: ``plan`` (euler) + ``simulate`` (LQR, the COMAU on the
   paper's reference, 1 ms steps) for a 3 s and a 30 s horizon, medians over ``repeats``, in a
   fresh subprocess each (so that neither inherits the other's memory). Target: the ratio of
   the two is 10 within 20% (8 to 12).
2. Memory bounded: a ``--long`` second horizon (default 600 s: 600,000 steps at 1 kHz) planned
   and simulated in a fresh subprocess, whose peak resident memory
   (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) must stay under 1 GiB.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

from common import machine, row

HERE = Path(__file__).resolve()


def child(horizon: float) -> None:
    """Plan and simulate one horizon; print wall times and peak RSS as JSON."""
    import resource
    import time

    from common import THETA0, pin_blas
    from dqlqr.control import LQRController
    from dqlqr.loop import simulate
    from dqlqr.planner import plan
    from dqlqr.robot import load_robot
    from dqlqr.trajectory import PaperTrajectory
    from dqlqr.weights import Weights

    with pin_blas():
        robot = load_robot("comau_smart_six")
        trajectory = PaperTrajectory()
        start = time.perf_counter()
        schedule = plan(trajectory, Weights.paper(r=0.001), horizon, 0.001)
        planned = time.perf_counter()
        trace = simulate(robot, THETA0, trajectory, LQRController(schedule), horizon, 0.001)
        done = time.perf_counter()
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "plan_s": planned - start,
                "simulate_s": done - planned,
                "steps": trace.t.size - 1,
                "error": trace.meta["metrics"]["error"],
                "peak_rss_mib": rss_kib / 1024,
            }
        )
    )


def run_child(horizon: float) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, str(HERE), "--child", str(horizon)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    result: dict[str, float] = json.loads(out.strip().splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--long", type=float, default=600.0)
    parser.add_argument("--child", type=float, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        child(args.child)
        return
    runs: dict[float, list[dict[str, float]]] = {3.0: [], 30.0: []}
    for _ in range(args.repeats):
        for horizon in runs:
            runs[horizon].append(run_child(horizon))

    def total(r: dict[str, float]) -> float:
        return r["plan_s"] + r["simulate_s"]

    med = {h: statistics.median(total(r) for r in rs) for h, rs in runs.items()}
    plan_ratio = statistics.median(r["plan_s"] for r in runs[30.0]) / statistics.median(
        r["plan_s"] for r in runs[3.0]
    )
    sim_ratio = statistics.median(r["simulate_s"] for r in runs[30.0]) / statistics.median(
        r["simulate_s"] for r in runs[3.0]
    )
    ratio = med[30.0] / med[3.0]
    long = run_child(args.long)
    print(machine())
    print(f"plan (euler) + simulate (LQR), COMAU, 1 ms steps, {args.repeats} rounds")
    print(row("3 s horizon (3,000 steps)", med[3.0], "s"))
    print(row("30 s horizon (30,000 steps)", med[30.0], "s"))
    print(f"30 s / 3 s: {ratio:.2f} (plan {plan_ratio:.2f}, simulate {sim_ratio:.2f})")
    ok = 8.0 <= ratio <= 12.0
    print(
        f"target 6a, linear cost: ratio {ratio:.2f} (target 10 +- 20%) {'PASS' if ok else 'FAIL'}"
    )
    steps = int(long["steps"])
    print(row(f"{args.long:g} s horizon ({steps:,} steps): plan", long["plan_s"], "s"))
    print(row(f"{args.long:g} s horizon ({steps:,} steps): simulate", long["simulate_s"], "s"))
    print(row("peak RSS", long["peak_rss_mib"], "MiB"))
    ok = long["peak_rss_mib"] < 1024
    print(
        f"target 6b, {steps:,} steps within 1 GiB: {long['peak_rss_mib']:.0f} MiB "
        f"{'PASS' if ok else 'FAIL'}"
    )


if __name__ == "__main__":
    main()
