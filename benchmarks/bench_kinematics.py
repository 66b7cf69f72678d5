"""Cost of the pose and pose Jacobian, and where it goes.

Run: ``python benchmarks/bench_kinematics.py [--robot NAME] [--calls 2000] [--repeats 7]``

Prints the cost per call in microseconds (the median and the best over the repeats of the mean
over the calls; on a busy machine the best is the steadier number) of
``robot.pose(q) + robot.pose_jacobian(q)`` and of ``robot.pose_and_jacobian(q)`` at random
configurations, the raw Pinocchio calls from Python as the floor, and a breakdown of
``pose_and_jacobian`` into its steps. BLAS is pinned to one thread (see notes/ecosystem.md:
threaded OpenBLAS makes small-matrix numpy much slower on this machine).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.robot import Robot, load_robot


def timings_us(
    fn: Callable[[np.ndarray], object], qs: np.ndarray, repeats: int
) -> tuple[float, float]:
    """Median and minimum over ``repeats`` of the mean time (us) of ``fn(q)`` over ``qs``."""
    for q in qs[:50]:  # warm up caches and lazy imports
        fn(q)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for q in qs:
            fn(q)
        times.append((time.perf_counter() - start) / len(qs) * 1e6)
    return statistics.median(times), min(times)


def breakdown(robot: Robot) -> dict[str, Callable[[np.ndarray], object]]:
    """The steps of ``Robot.pose_and_jacobian``, each on its own (inputs prepared outside)."""
    model, data, fid = robot.model, robot.data, robot.frame_id
    rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    M = data.oMf[fid]
    R = np.asarray(M.rotation)
    p = np.asarray(M.translation)
    r = dq.quat_from_matrix(R)
    h = dq.from_pose(r, p)
    J6 = np.asarray(pin.computeFrameJacobian(model, data, robot.neutral(), fid, rf))
    H = dq.hminus(h)

    def assemble(_: np.ndarray) -> object:
        xi = np.zeros((8, robot.nv))
        xi[1:4] = J6[3:]
        xi[5:8] = J6[:3] + np.cross(p, J6[3:], axis=0)
        return xi

    xi = assemble(J6)
    return {
        "validation (check_q)": robot.check_q,
        "pin.computeFrameJacobian": lambda q: pin.computeFrameJacobian(model, data, q, fid, rf),
        "read oMf rotation/translation": lambda q: (
            np.asarray(data.oMf[fid].rotation),
            np.asarray(data.oMf[fid].translation),
        ),
        "quat_from_matrix (Shepperd)": lambda q: dq.quat_from_matrix(R),
        "sign chain (_sign_quaternion)": robot._sign_quaternion,
        "from_pose": lambda q: dq.from_pose(r, p),
        "hminus (8x8)": lambda q: dq.hminus(h),
        "twist matrix [0; Jw; 0; Jv + p x Jw]": assemble,
        "0.5 * H8- @ xi": lambda q: 0.5 * H @ xi,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="comau_smart_six")
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    robot = load_robot(args.robot)
    rng = np.random.default_rng(0)
    qs = np.array([robot.random_configuration(rng) for _ in range(args.calls)])
    model, data, fid = robot.model, robot.data, robot.frame_id
    rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def pin_reference(q: np.ndarray) -> None:
        pin.framesForwardKinematics(model, data, q)
        pin.computeFrameJacobian(model, data, q, fid, rf)

    def pose_then_jacobian(q: np.ndarray) -> None:
        robot.pose(q)
        robot.pose_jacobian(q)

    print(
        f"dqlqr {dqlqr.__version__}, pinocchio {pin.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}"
    )
    print(
        f"robot {robot.name} (nq={robot.nq}, nv={robot.nv}, frame {robot.frame!r}); "
        f"{args.calls} random configurations x {args.repeats} repeats; BLAS on 1 thread"
    )
    with threadpool_limits(1):
        rows = {
            "robot.pose(q) + robot.pose_jacobian(q)": timings_us(
                pose_then_jacobian, qs, args.repeats
            ),
            "robot.pose_and_jacobian(q)": timings_us(robot.pose_and_jacobian, qs, args.repeats),
            "robot.pose(q)": timings_us(robot.pose, qs, args.repeats),
            "robot.pose_jacobian(q)": timings_us(robot.pose_jacobian, qs, args.repeats),
            "reference: pin.framesForwardKinematics + pin.computeFrameJacobian": timings_us(
                pin_reference, qs, args.repeats
            ),
        }
        steps = {name: timings_us(fn, qs, args.repeats) for name, fn in breakdown(robot).items()}

    width = max(len(k) for k in [*rows, *steps]) + 2
    print(f"\n{'call':<{width}}{'median us':>10}{'best us':>10}")
    for name, (med, best) in rows.items():
        print(f"{name:<{width}}{med:>10.1f}{best:>10.1f}")
    total_best = rows["robot.pose_and_jacobian(q)"][1]
    print("\nbreakdown of robot.pose_and_jacobian(q), each step timed on its own")
    print(f"{'step':<{width}}{'median us':>10}{'best us':>10}{'share':>8}")
    for name, (med, best) in steps.items():
        print(f"{name:<{width}}{med:>10.1f}{best:>10.1f}{best / total_best:>8.0%}")
    rest = total_best - sum(best for _, best in steps.values())
    label = "(the rest: glue, and steps run in sequence, not each in a warm loop)"
    print(f"{label:<{width}}{'':>10}{rest:>10.1f}{rest / total_best:>8.0%}")


if __name__ == "__main__":
    main()
