"""Target 1 of issue 6: ``pose`` + ``pose_jacobian`` vs DQ Robotics' fkm + pose_jacobian.

Run: ``python benchmarks/bench_kinematics.py [--calls 2000] [--repeats 9]``

Both sides evaluate the COMAU Smart Six at the same random configurations (a far jump each
time, so ``pose`` takes its sign from the chain product; ``pose_jacobian`` at the same ``q``
then takes it from that pose), BLAS pinned to one
thread, the two taking turns over ``repeats`` rounds; the cost per call is the median over the
rounds. Target: ratio ours / DQ Robotics <= 1.0. Also printed: ``pose_and_jacobian`` (one
call), the same along a closed-loop-like path (small steps: the sign from the previous pose),
and the floor of the Pinocchio calls and array creation alone that the pose path cannot avoid.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from common import (
    check_peer_model,
    comau_dqrobotics,
    interleaved,
    machine,
    med,
    pin_blas,
    row,
    verdict,
)
from dqlqr.robot import load_robot


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()

    with pin_blas():
        robot = load_robot("comau_smart_six")
        peer = comau_dqrobotics()
        check_peer_model(peer, robot)
        rng = np.random.default_rng(0)
        qs = [robot.random_configuration(rng) for _ in range(args.calls)]
        path = [robot.home + 0.001 * k * np.ones(6) for k in range(args.calls)]
        model, data, fid = robot.model, robot.data, robot.frame_id
        world = pin.ReferenceFrame.WORLD
        jk = np.zeros((8, 48))
        J6 = np.zeros((6, 6))

        def ours() -> None:
            for q in qs:
                robot.pose(q)
                robot.pose_jacobian(q)

        def ours_one_call() -> None:
            for q in qs:
                robot.pose_and_jacobian(q)

        def ours_path() -> None:
            for q in path:
                robot.pose(q)
                robot.pose_jacobian(q)

        def peer_calls() -> None:
            for q in qs:
                peer.fkm(q)
                peer.pose_jacobian(q)

        def floor() -> None:
            # what pose + pose_jacobian must call whatever the Python around it
            for q in qs:
                pin.framesForwardKinematics(model, data, q)
                pin.SE3ToXYZQUAT(data.oMf[fid]).tolist()
                np.array((1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                pin.computeFrameJacobian(model, data, q, fid, world)
                pin.SE3ToXYZQUAT(pin.updateFramePlacement(model, data, fid)).tolist()
                h = np.array((1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                (h @ jk).reshape(8, 6) @ J6

        times = interleaved(
            {
                "ours": ours,
                "peer": peer_calls,
                "ours_one_call": ours_one_call,
                "ours_path": ours_path,
                "floor": floor,
            },
            args.repeats,
        )

    per_call = {name: med(ts) / args.calls * 1e6 for name, ts in times.items()}
    ratio = med([a / b for a, b in zip(times["ours"], times["peer"], strict=True)])
    print(machine())
    print(f"COMAU, {args.calls} random configurations x {args.repeats} rounds, BLAS 1 thread")
    print(row("dqlqr robot.pose(q) + robot.pose_jacobian(q)", per_call["ours"], "us"))
    print(row("DQ Robotics fkm(q) + pose_jacobian(q)", per_call["peer"], "us"))
    print(row("dqlqr robot.pose_and_jacobian(q)", per_call["ours_one_call"], "us"))
    print(row("dqlqr pose + pose_jacobian along a path (small steps)", per_call["ours_path"], "us"))
    print(row("floor: the Pinocchio calls and arrays alone", per_call["floor"], "us"))
    print(verdict(ratio, 1.0, "target 1, pose + pose_jacobian vs fkm + pose_jacobian"))


if __name__ == "__main__":
    main()
