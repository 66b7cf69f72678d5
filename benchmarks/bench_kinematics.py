"""Issue 10, point 5, target 3: ``pose`` + ``pose_jacobian`` vs DQ Robotics' fkm + pose_jacobian.

Run: ``python benchmarks/bench_kinematics.py [--calls 2000] [--repeats 9]``

Both sides evaluate the COMAU Smart Six at the same random configurations, BLAS pinned to one
thread, taking turns over ``repeats`` rounds; the cost per call is the median over the rounds.
Ours are pure functions of ``q``: each call takes its sign from the chain product. Targets:

- ``robot.pose(q)`` + ``robot.pose_jacobian(q)`` (single calls) / DQ Robotics' ``fkm`` +
  ``pose_jacobian`` <= 1.0;
- ``robot.pose_and_jacobian_many(Q)`` per configuration (one call for all of them, the
  batched kinematics the closed loop uses, each pose on the side of the row of ``side_of``)
  / the same peer <= 0.3.

Also printed: ``pose_and_jacobian`` (one call), the same with ``side_of`` (a real-time loop's
continuity), the batched call without ``side_of`` (the chain product vectorised), and the floor
of the Pinocchio calls and array creation alone.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from common import (
    checked_peer,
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
        peer = checked_peer(robot)
        rng = np.random.default_rng(0)
        qs = [robot.random_configuration(rng) for _ in range(args.calls)]
        path = [np.asarray(robot.home) + 0.001 * k * np.ones(6) for k in range(args.calls)]
        model, data, fid = robot.model, robot.data, robot.frame_id
        world = pin.ReferenceFrame.WORLD
        jkt = np.zeros((48, 8))
        J6 = np.zeros((6, 6))

        def ours() -> None:
            for q in qs:
                robot.pose(q)
                robot.pose_jacobian(q)

        def ours_one_call() -> None:
            for q in qs:
                robot.pose_and_jacobian(q)

        def ours_path() -> None:
            h = robot.pose(path[0])
            for q in path:
                h, _ = robot.pose_and_jacobian(q, side_of=h)

        Q = np.array(qs)
        H = robot.pose_and_jacobian_many(Q)[0]

        def ours_many() -> None:
            robot.pose_and_jacobian_many(Q, side_of=H)

        def ours_many_chain() -> None:
            robot.pose_and_jacobian_many(Q)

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
                jkt.dot(h).reshape(8, 6).dot(J6)  # as pose_and_jacobian does

        times = interleaved(
            {
                "ours": ours,
                "peer": peer_calls,
                "ours_one_call": ours_one_call,
                "ours_path": ours_path,
                "ours_many": ours_many,
                "ours_many_chain": ours_many_chain,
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
    print(row("dqlqr pose_and_jacobian(q, side_of=h) along a path", per_call["ours_path"], "us"))
    print(row("dqlqr pose_and_jacobian_many(Q, side_of=H), per row", per_call["ours_many"], "us"))
    print(
        row(
            "dqlqr pose_and_jacobian_many(Q), chain sign, per row",
            per_call["ours_many_chain"],
            "us",
        )
    )
    print(row("floor: the Pinocchio calls and arrays alone", per_call["floor"], "us"))
    print(verdict(ratio, 1.0, "pose + pose_jacobian vs fkm + pose_jacobian"))
    many = med([a / b for a, b in zip(times["ours_many"], times["peer"], strict=True)])
    print(verdict(many, 0.3, "batched call per configuration vs fkm + pose_jacobian"))


if __name__ == "__main__":
    main()
