"""Issue 16: the warm-started Crocoddyl solve of the paper scenario, and its gap.

Run: ``python benchmarks/bench_optimality.py [--repeats 3] [--step 0.001]``

The paper scenario (``dqlqr.load_scenario("paper")``: COMAU from theta0, LQR r = 0.001, 3 s; its
file's grid is 1 ms, 3000 steps; ``--step 0.01`` measures the 10 ms grid, 300 steps). The LQR run
is simulated once; then FDDP is solved warm-started from it, ``repeats`` times, each on a freshly
built problem (building it is part of the solve's cost: the per-node reference maps and weight
roots). Target: the median solve (problem build + FDDP) at most 3 s. Also printed: the
iterations, whether FDDP converged, ``J`` of the run and the optimum, and the gap (the issue's
figure is 0.08%). BLAS on one thread.
"""

from __future__ import annotations

import argparse
import time

import crocoddyl
import numpy as np

import dqlqr
from common import machine, med, pin_blas
from dqlqr import ocp
from dqlqr.cost import TrackingCost, kinematics
from dqlqr.optimality import DEFAULT_EPS, TOLERANCE

TARGET_S = 3.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--step", type=float, default=None, help="grid step (s); default 1 ms")
    args = parser.parse_args()
    scn = dqlqr.load_scenario("paper")
    if args.step is not None:
        scn = scn.with_overrides(step=args.step)
    with pin_blas():
        trace = scn.simulate()
        fk, _ = kinematics(scn.robot, trace.q)
        tracking = TrackingCost.for_run(trace, scn.weights, fk, scn.disturbance)
        n = tracking.n_steps
        J_run = dqlqr.cost(trace, scn.weights, scn.robot)
        times, cpu, iters, conv, J_opt = [], [], [], [], []
        for _ in range(args.repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            solver = crocoddyl.SolverFDDP(ocp.problem(scn.robot, tracking, scn.q0, DEFAULT_EPS))
            solver.th_stop = TOLERANCE
            ok = solver.solve(list(trace.q), list(trace.qdot[:n]), 100, True)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
            iters.append(int(solver.iter))
            conv.append(bool(ok))
            J_opt.append(tracking.rollout(scn.robot, np.array(solver.xs), np.array(solver.us)))
    t = med(times)
    gap = (J_run - J_opt[-1]) / J_run
    print(f"machine: {machine()}, crocoddyl {crocoddyl.__version__}")
    print(f"grid: {n} steps of {scn.step:g} s; eps = {DEFAULT_EPS:g}, th_stop = {TOLERANCE:g}")
    print(
        f"solve (build + FDDP), median of {args.repeats}: {t:.3f} s  (runs: "
        + ", ".join(f"{x:.3f}" for x in times)
        + ")"
    )
    print(f"  CPU time of the process, median: {med(cpu):.3f} s (steadier on a loaded machine)")
    print(f"iterations {iters}, converged {conv}")
    print(f"J_run = {J_run:.9g}, J_opt = {J_opt[-1]:.9g}, gap = {100 * gap:.4f}% (issue: 0.08%)")
    print(f"target: solve <= {TARGET_S:g} s: {'PASS' if t <= TARGET_S else 'FAIL'}")


if __name__ == "__main__":
    main()
