"""Issue 30, speed: the DQ-LQR family's plan and control step against the paper's LQR.

Run: ``python benchmarks/bench_family.py [--repeats 7] [--steps 3000]``

Side by side in one process, taking turns, BLAS on one thread:

- plan: the paper's run (3 s at 1 ms, the paper's weights, r = 0.001) planned as the paper's
  8-state LQR and as the 16-state rate-penalised LQR (``rate = 1e-5``), with the same solver,
  for each of euler, rk4 and lsoda. Target: 16-state within 4x the 8-state plan.
- control step: the real-time step of one run (``robot.pose_and_jacobian``, ``controller.command``
  (error, ``N``, pseudo-inverse, the law), ``pin.integrate``) on the COMAU for ``steps`` steps,
  the rate law (its command the state: ``u_k = u_{k-1} + tau w_k``, one more 8x8 product)
  against today's LQR; and the offline loop's step (``dqlqr.simulate``, a batch of one).
  Target: within 1.2x today's LQR step.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import pinocchio as pin

from common import THETA0, interleaved, machine, med, pin_blas, row, verdict
from dqlqr.control import LQRController
from dqlqr.loop import simulate
from dqlqr.planner import plan
from dqlqr.robot import load_robot
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights

RATE = 1e-5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    step, horizon = 0.001, 3.0
    paper_w = Weights.paper(r=0.001)
    rate_w = paper_w.replace(rate=RATE)
    trajectory = PaperTrajectory()
    print(machine())
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    ok = True
    with pin_blas():
        print(f"plan: the paper's run, {horizon:g} s at {step * 1e3:g} ms, {args.repeats} rounds")
        for solver in ("euler", "rk4", "lsoda"):
            reps = args.repeats if solver != "rk4" else max(3, args.repeats // 2)
            times = interleaved(
                {
                    "8": lambda s=solver: plan(trajectory, paper_w, horizon, step, s),
                    "16": lambda s=solver: plan(trajectory, rate_w, horizon, step, s),
                },
                reps,
            )
            ratio = med([a / b for a, b in zip(times["16"], times["8"], strict=True)])
            print(row(f"  {solver}: 8-state plan", med(times["8"]) * 1e3, "ms"))
            print(row(f"  {solver}: 16-state plan (rate law)", med(times["16"]) * 1e3, "ms"))
            print("  " + verdict(ratio, 4.0, f"{solver} 16-state / 8-state plan"))
            ok &= ratio <= 4.0

        robot = load_robot("comau_smart_six")
        n = args.steps
        h_run = n * step
        h_d, dh_d = trajectory.sample(np.arange(n + 1) * step)
        sched = {
            "lqr": plan(trajectory, paper_w, h_run, step),
            "rate": plan(trajectory, rate_w, h_run, step),
        }
        model = robot.model

        def realtime(kind: str) -> None:
            controller = LQRController(sched[kind])
            q = THETA0.copy()
            h = robot.pose(q)
            for k in range(n + 1):
                h, J = robot.pose_and_jacobian(q, side_of=h)
                cmd = controller.command(k, h, J, h_d[k], dh_d[k])
                q = pin.integrate(model, q, cmd.qdot * step)

        def offline(kind: str) -> None:
            simulate(robot, THETA0, trajectory, LQRController(sched[kind]), h_run, step)

        times = interleaved(
            {
                "rt_lqr": lambda: realtime("lqr"),
                "rt_rate": lambda: realtime("rate"),
                "off_lqr": lambda: offline("lqr"),
                "off_rate": lambda: offline("rate"),
            },
            args.repeats,
        )
    print(f"control step: COMAU, paper's reference, {n + 1} steps x {args.repeats} rounds")
    for tag, what in (("rt", "real-time step (controller.command)"), ("off", "offline loop")):
        a, b = times[f"{tag}_rate"], times[f"{tag}_lqr"]
        print(row(f"  {what}: today's LQR", med(b) / (n + 1) * 1e6, "us"))
        print(row(f"  {what}: rate law", med(a) / (n + 1) * 1e6, "us"))
        ratio = med([x / y for x, y in zip(a, b, strict=True)])
        print("  " + verdict(ratio, 1.2, f"{what}, rate law / today's LQR"))
        ok &= ratio <= 1.2
    print("ALL PASS" if ok else "SOME FAIL")


if __name__ == "__main__":
    main()
