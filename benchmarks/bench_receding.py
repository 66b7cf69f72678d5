"""Issue 22: the replan of a receding-horizon window, 0.5 s at 1 ms, against its 5 ms budget.

Run: ``python benchmarks/bench_receding.py [--window 0.5] [--replans 60] [--repeats 5]``

Each replan is :meth:`dqlqr.planner.receding.RecedingHorizon.plan` (the reference sampled on
the window's 501 points, the paper's Euler recursion backwards over it, the schedule built),
at windows spread over the paper's 3 s horizon, BLAS on one thread. Taking turns with it, the
full-horizon plan of the same scenario (3000 steps), so that a loaded machine shows as both
slowing down together. Printed: median, p99 and max of the replans, and the share of a replan
period of 10 ms and of 1 ms (a replan every cycle) one median replan takes, and the replans'
CPU time (``time.thread_time``: a loaded machine's waits left out); then the pieces of
a replan: the views of the grid-point data the windows share (``RecedingHorizon.terms``), a
fill of :attr:`~dqlqr.planner.solvers.WindowTerms.chunk` new points (windows 50 steps apart,
as here, need one every fifth window or so; replanned every step, every 256th), and the floor
of the recursion: the four numpy calls of one euler step on 9x9 arrays, timed alone, times the
steps.

Target: median replan <= 5 ms.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from common import machine, pin_blas, verdict
from dqlqr.planner.receding import RecedingHorizon
from dqlqr.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=0.5)
    parser.add_argument("--replans", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine())
    with pin_blas():
        scn = load_scenario("paper")
        rh = RecedingHorizon(
            scn.trajectory, scn.weights, window=args.window, replan=scn.step, step=scn.step,
            horizon=scn.horizon,
        )  # fmt: skip
        starts = np.linspace(0, scn.n_steps - 1, args.replans).astype(int)
        rh.plan(0)
        scn.plan()
        replans: list[float] = []
        cpus: list[float] = []
        fulls: list[float] = []
        for _ in range(args.repeats):
            for j in starts:
                c0, t0 = time.thread_time(), time.perf_counter()
                rh.plan(int(j))
                replans.append(time.perf_counter() - t0)
                cpus.append(time.thread_time() - c0)
            t0 = time.perf_counter()
            scn.plan()
            fulls.append(time.perf_counter() - t0)
    med = statistics.median(replans) * 1e3
    p99 = float(np.percentile(replans, 99)) * 1e3
    full = statistics.median(fulls) * 1e3
    n = round(args.window / scn.step)
    print(f"replan of a {args.window:g} s window at {scn.step * 1e3:g} ms ({n} steps): median "
          f"{med:.2f} ms, p99 {p99:.2f} ms, max {max(replans) * 1e3:.2f} ms "
          f"({len(replans)} replans)")  # fmt: skip
    print(
        f"full-horizon plan, {scn.n_steps} steps, taking turns: median {full:.2f} ms "
        f"({full / scn.n_steps * 1e3:.2f} us a step; the replan {med / n * 1e3:.2f} us a step)"
    )
    print(f"share of the replan period: {med / 10:.0%} of 10 ms, {med / 1:.0%} of 1 ms")
    cpu = statistics.median(cpus) * 1e3
    print(
        f"its CPU time (the thread's, without the waits of a loaded machine): median {cpu:.2f} ms, "
        f"p99 {float(np.percentile(cpus, 99)) * 1e3:.2f} ms ({cpu / 10:.0%} of 10 ms)"
    )
    pieces(rh, starts, n)
    print(verdict(med / 5.0, 1.0, "median replan / 5 ms"))


def pieces(rh: RecedingHorizon, starts: np.ndarray, n: int) -> None:
    """Print the shared data's share of a replan and the numpy floor of its recursion."""
    terms = rh.terms
    if terms is None:
        return
    with pin_blas():
        views = []
        for j in starts:
            first = int(j) * rh.n_replan
            t0 = time.perf_counter()
            terms.window(first, min(first + rh.n_window, rh.n_horizon))
            views.append(time.perf_counter() - t0)
        fills = []
        for _ in range(5):
            fresh = type(terms)(rh.trajectory, rh.weights, rh.step, rh.n_horizon)
            t0 = time.perf_counter()
            fresh.window(0, 1)
            fills.append(time.perf_counter() - t0)
        # one euler step of the scaled recursion (dqlqr.planner.solvers._euler): 4 calls
        rng = np.random.default_rng(0)
        z, mat, q = rng.normal(size=(3, 9, 9))
        a, top, y, out = (
            rng.normal(size=(8, 9)),
            np.empty((8, 9)),
            np.empty((9, 9)),
            np.empty((9, 9)),
        )
        yt, z8 = y.T, z[:8]
        calls = {
            "subtract": lambda: np.subtract(a, z8, out=top),
            "dot": lambda: z.dot(mat, out=y),  # as _euler calls it
            "add Y + Y^T": lambda: np.add(y, yt, out=out),
            "+= Q": lambda: out.__iadd__(q),
        }
        floor = {}
        for name, call in calls.items():
            best = []
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(2000):
                    call()
                best.append((time.perf_counter() - t0) / 2000)
            floor[name] = min(best) * 1e6
    step_us = sum(floor.values())
    print(
        f"pieces: the shared data's views {statistics.median(views) * 1e3:.3f} ms a window; a fill "
        f"of {terms.chunk} new points {statistics.median(fills) * 1e3:.2f} ms"
    )
    print(
        "floor of the recursion: "
        + ", ".join(f"{k} {v:.2f}" for k, v in floor.items())
        + f" us: {step_us:.2f} us a step, {step_us * n / 1e3:.2f} ms for {n} steps"
    )


if __name__ == "__main__":
    main()
