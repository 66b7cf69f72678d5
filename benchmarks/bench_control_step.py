"""Issue 10, point 5, target 4: one DQ-LQR control step against the DQ Robotics K+FF step.

Run: ``python benchmarks/bench_control_step.py [--steps 3000] [--repeats 7]``

Both run the paper's closed loop on the COMAU Smart Six for ``steps`` steps of 1 ms, BLAS on one
thread, taking turns over ``repeats`` rounds; the cost of a step is the median round over the
steps.

- ours, a real controller's step: ``robot.pose_and_jacobian(q, side_of=h)`` (pose and
  Jacobian, the pose on the side of the previous one),
  ``controller.command(k, h, J, h_d, dh_d)`` (error, ``N``, pseudo-inverse with its ``s_min``,
  the LQR law from the schedule), ``pin.integrate`` (the joint update). The reference arrives as
  samples on the grid (``trajectory.sample`` once), as the library does.
- the peer, as a DQ Robotics user writes the paper's K+FF loop: ``fkm``, ``pose_jacobian``, the
  reference built from DQ objects each step, ``haminus8``, ``C8``, ``numpy.linalg.pinv``.
  Also printed: the same loop fed with precomputed reference samples (wrapped in DQ objects).

Target: ratio ours / DQ Robotics <= 0.2.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from common import (
    THETA0,
    checked_peer,
    interleaved,
    machine,
    med,
    peer_kff_loop,
    peer_kff_loop_dq_reference,
    pin_blas,
    row,
    verdict,
)
from dqlqr.control import LQRController
from dqlqr.planner import plan
from dqlqr.robot import load_robot
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    n, step = args.steps, 0.001

    with pin_blas():
        robot = load_robot("comau_smart_six")
        peer = checked_peer(robot)
        trajectory = PaperTrajectory()
        horizon = n * step
        controller = LQRController(plan(trajectory, Weights.paper(r=0.001), horizon, step))
        h_d, dh_d = trajectory.sample(np.arange(n + 1) * step)
        model = robot.model

        def ours() -> None:
            q = THETA0.copy()
            h = robot.pose(q)
            for k in range(n + 1):
                h, J = robot.pose_and_jacobian(q, side_of=h)  # continuity, as a real loop
                cmd = controller.command(k, h, J, h_d[k], dh_d[k])
                q = pin.integrate(model, q, cmd.qdot * step)

        times = interleaved(
            {
                "ours": ours,
                "peer": lambda: peer_kff_loop_dq_reference(peer, THETA0, n, step),
                "peer_samples": lambda: peer_kff_loop(peer, THETA0, h_d, dh_d, step),
            },
            args.repeats,
        )

    per_step = {name: med(ts) / (n + 1) * 1e6 for name, ts in times.items()}
    ratio = med([a / b for a, b in zip(times["ours"], times["peer"], strict=True)])
    ratio_samples = med([a / b for a, b in zip(times["ours"], times["peer_samples"], strict=True)])
    print(machine())
    print(f"COMAU, paper's reference, {n + 1} steps x {args.repeats} rounds, BLAS 1 thread")
    print(
        row("dqlqr LQR step (pose, J, e, N, pinv + s_min, law, integrate)", per_step["ours"], "us")
    )
    print(
        row("DQ Robotics K+FF step (reference from DQ objects each step)", per_step["peer"], "us")
    )
    print(
        row("DQ Robotics K+FF step (reference samples precomputed)", per_step["peer_samples"], "us")
    )
    print(f"ratio against the precomputed-samples peer: {ratio_samples:.3f}")
    print(verdict(ratio, 0.2, "LQR step vs the DQ Robotics K+FF step"))


if __name__ == "__main__":
    main()
