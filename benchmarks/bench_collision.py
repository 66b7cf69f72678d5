"""Issue 31: the self-collision rows' cost, far from contact and near it, against mink and pink.

Run: ``python benchmarks/bench_collision.py [--steps 1500] [--repeats 5]``

1. **Far from contact.** The Panda (44 SRDF-filtered pairs of convex hulls) under the K
   controller (``k = 10``, 1 ms steps) towards a set point 7 cm from its home, the URDF's
   position and velocity limits enforced: the closed loop's step (pose and Jacobian, the law,
   the pseudo-inverse, ``ConstraintStage.step_one``, ``pin.integrate``, as
   ``bench_constraints.py`` times it) with ``[collisions]`` (margin 1 cm, detection 5 cm)
   against the same step without it. Every pair stays beyond 10 cm, so no row is active: what
   is timed is the check. Target: at most 1.3x.
2. **Near contact: the collision phase.** At the configurations of a run that folds the
   Panda's hand into its base (``tests/collision_reference.py``) where a self-collision row was
   active, the rows of the same 44 pairs of the same hulls from each library, taking turns:
   ours, ``GeometryRows.rows_into`` (forward kinematics, the broad phase, coal's distances for
   the pairs within detection, the Jacobians, the rows); mink 1.3's
   ``CollisionAvoidanceLimit.compute_qp_inequalities`` after ``Configuration.update`` (MuJoCo's
   ``mj_geomDistance`` on the MuJoCo model of the same URDF, whose meshes MuJoCo collides as
   their convex hulls; its bounding-sphere broad phase on, detection 5 cm); pink 4.4's
   ``SelfCollisionBarrier`` (``Configuration.update``, which runs ``computeDistances`` on all
   pairs, then ``compute_barrier`` and ``compute_jacobian`` over all 44 pairs). Target: ours at
   most mink's. Ours has two rows per pair (this step's witness points and the step before's,
   :meth:`~dqlqr.constraints.collision.GeometryRows.rows_into`), mink one; the last figure is
   ours with this step's rows alone.

BLAS on one thread; medians of per-call times, the median over rounds.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from common import interleaved, machine, pin_blas, row, verdict
from dqlqr import dualquat as dq
from dqlqr.constraints import ConstraintStage
from dqlqr.constraints.collision import ArmGeometry
from dqlqr.constraints.obstacles import SelfCollision
from dqlqr.control import ProportionalController
from dqlqr.dualquat import ONE, hminus_c8
from dqlqr.limits import SOLVED, JointLimits
from dqlqr.robot import load_robot

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from collision_reference import folding_reference

K_GAIN = 10.0
MARGIN, DETECTION = 0.01, 0.05


def our_loop(
    robot: Any, stage: ConstraintStage, target: np.ndarray, n: int, step: float
) -> tuple[list[float], int]:
    """The closed loop of ``n`` steps: per step its time; the number of solved steps."""
    pinv = ProportionalController(K_GAIN).pinv
    model = robot.model
    hc = hminus_c8(target)
    q = np.asarray(robot.home, dtype=np.float64).copy()
    h = robot.pose(q)
    times, solved = [], 0
    clock = time.perf_counter
    for k in range(n):
        start = clock()
        h, J = robot.pose_and_jacobian(q, side_of=h)
        b = K_GAIN * (ONE - hc.dot(h))
        N = hc.dot(J)
        qdot, _ = pinv.solve(N, b)
        qdot, flag = stage.step_one(k, q, qdot, N, b)
        q_next = pin.integrate(model, q, qdot * step)
        times.append(clock() - start)
        solved += bool(flag & SOLVED)
        q = q_next
    return times, solved


def near_configurations(robot: Any, arm: ArmGeometry) -> list[np.ndarray]:
    """The steps and configurations of the folding run where a self-collision row was
    active (most of them one after another)."""
    import dqlqr

    sc = SelfCollision(name="self-collision", margin=MARGIN, detection=DETECTION, arm_model=arm)
    trace = dqlqr.simulate(
        robot,
        robot.home,
        folding_reference(robot),
        dqlqr.FeedforwardController(20.0),
        horizon=1.5,
        step=0.005,
        obstacles=(sc,),
        limits=JointLimits.from_robot(robot),
    )
    active = trace.records["constraint_obstacles"].any(axis=1)
    return [(k, trace.q[k]) for k in np.flatnonzero(active).tolist()]


def mink_phase(robot: Any, sc: SelfCollision) -> Any:
    import mink
    import mujoco

    from dqlqr.loop.mujoco import build_model

    arm = sc.arm_model
    model = build_model(robot, step=1e-3, obstacles=(sc,))
    geoms: dict[str, list[int]] = {}
    for g in range(model.ngeom):
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
        geoms.setdefault(body, []).append(g)
    links = sorted({(arm.objects[a][1], arm.objects[b][1]) for a, b in arm.pairs})
    pairs = [(geoms[a], geoms[b]) for a, b in links]
    limit = mink.CollisionAvoidanceLimit(
        model,
        pairs,
        minimum_distance_from_collisions=MARGIN,
        collision_detection_distance=DETECTION,
    )
    configuration = mink.Configuration(model)
    n_pairs = sum(len(a) * len(b) for a, b in pairs)

    def phase(k: int, q: np.ndarray) -> Any:
        configuration.update(q)
        return limit.compute_qp_inequalities(configuration, 1e-3)

    return phase, n_pairs


def pink_phase(robot: Any, arm: ArmGeometry) -> Any:
    import pink
    from pink.barriers import SelfCollisionBarrier

    geom = pin.GeometryModel()
    for name, _, joint, placement, g in arm.objects:
        geom.addGeometryObject(pin.GeometryObject(name, joint, placement, g))
    for a, b in arm.pairs:
        geom.addCollisionPair(pin.CollisionPair(a, b))
    data = robot.model.createData()
    gdata = pin.GeometryData(geom)
    configuration = pink.Configuration(
        robot.model, data, np.asarray(robot.home), collision_model=geom, collision_data=gdata
    )
    barrier = SelfCollisionBarrier(n_collision_pairs=len(arm.pairs), d_min=MARGIN)

    def phase(k: int, q: np.ndarray) -> Any:
        configuration.update(q)
        return barrier.compute_barrier(configuration), barrier.compute_jacobian(configuration)

    return phase


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    n, step = args.steps, 0.001
    print(machine())
    with pin_blas():
        robot = load_robot("panda")
        arm = ArmGeometry(robot)
        sc = SelfCollision(name="self-collision", margin=MARGIN, detection=DETECTION, arm_model=arm)
        limits = JointLimits.from_robot(robot)
        h0 = robot.pose(robot.home)
        target = dq.from_pose(dq.rotation(h0), dq.translation(h0) + np.array([0.05, 0.05, 0.0]))

        # 1. far from contact
        rounds: dict[str, list[float]] = {"without": [], "with": []}
        for r in range(args.repeats + 1):
            t0, s0 = our_loop(
                robot, ConstraintStage(robot, limits, [], 1, n, step), target, n, step
            )
            t1, s1 = our_loop(
                robot, ConstraintStage(robot, limits, [sc], 1, n, step), target, n, step
            )
            if s0 or s1:
                raise SystemExit("a row was active in the far problem: move the set point")
            if r:
                rounds["without"].append(statistics.median(t0))
                rounds["with"].append(statistics.median(t1))
        without = statistics.median(rounds["without"])
        with_ = statistics.median(rounds["with"])
        print(
            f"\n1. Panda, {len(arm.pairs)} pairs, far from contact ({n} steps, "
            f"{args.repeats} rounds)"
        )
        print(row("constrained step, no [collisions]", 1e6 * without, "us"))
        print(row("constrained step, [collisions]", 1e6 * with_, "us"))
        print(verdict(with_ / without, 1.3, "with [collisions] / without"))

        # what the broad phase saves: the distances of the stage's check, far and near
        from dqlqr.constraints.rows import ObstacleRows

        ours = ObstacleRows(robot, (sc,))
        qs = near_configurations(robot, arm)
        rng = np.random.default_rng(0)
        far = [np.asarray(robot.home) + 0.05 * rng.standard_normal(robot.nv) for _ in range(200)]
        g = ours.geometry
        assert g is not None
        for label, configs in (
            ("far (home +- 0.05 rad)", far),
            ("near (the fold)", [q for _, q in qs]),
        ):
            skipped = np.mean([np.mean(np.array(ours.distances(q)) >= DETECTION) for q in configs])
            t = interleaved(
                {
                    "broad": lambda configs=configs: [ours.distances(q) for q in configs],
                    "all": lambda configs=configs: [ours.distances(q, exact=True) for q in configs],
                },
                args.repeats,
            )
            broad = statistics.median(t["broad"]) / len(configs)
            every = statistics.median(t["all"]) / len(configs)
            print(f"\nbroad phase, {label}: {100 * skipped:.0f}% of the pairs skipped")
            print(row("  distances, broad phase + coal within detection", 1e6 * broad, "us"))
            print(row("  distances, coal on every pair (computeDistances)", 1e6 * every, "us"))

        # 2. near contact: the collision phase
        A, c = np.zeros((ours.n_rows, robot.nv)), np.zeros(ours.n_rows)
        mink_fn, mink_pairs = mink_phase(robot, sc)
        pink_fn = pink_phase(robot, arm)
        fns = {
            # as the stage calls it: run 0 at step k (its rows at the step before's witness
            # points too, where the step before had rows)
            "dqlqr GeometryRows.rows_into": lambda k, q: ours.rows_into(q, A, c, run=(0, k)),
            "mink CollisionAvoidanceLimit": mink_fn,
            "pink SelfCollisionBarrier": pink_fn,
        }
        times: dict[str, list[float]] = {k: [] for k in fns}
        clock = time.perf_counter
        for _ in range(args.repeats):
            for k, q in qs:
                for name, fn in fns.items():
                    start = clock()
                    fn(k, q)
                    times[name].append(clock() - start)
        print(
            f"\n2. near contact, {len(qs)} configurations x {args.repeats}; pairs: ours "
            f"{len(arm.pairs)}, mink {mink_pairs}, pink {len(arm.pairs)}"
        )
        med = {k: statistics.median(v) for k, v in times.items()}
        for name, t in med.items():
            print(row(name, 1e6 * t, "us"))
        ratio = med["dqlqr GeometryRows.rows_into"] / med["mink CollisionAvoidanceLimit"]
        print(verdict(ratio, 1.0, "ours / mink"))
        # at one configuration, the fastest of rounds of many calls: less of the machine's
        # noise than a median over configurations
        k, q = qs[len(qs) // 2]
        best = {}
        for name, fn in fns.items():
            calls = 20 if name.startswith("pink") else 1000
            # the same configuration at steps k, k + 1, ...: ours makes the rows at the step
            # before's witness points at every call, as on consecutive steps near contact
            steps = itertools.count(k)
            best[name] = (
                min(
                    timeit.repeat(
                        lambda fn=fn, steps=steps: fn(next(steps), q),
                        number=calls,
                        repeat=args.repeats,
                    )
                )
                / calls
            )
        # ours without the rows at the step before's witness points (no run): what they cost
        best["dqlqr rows_into, this step's witness rows only"] = (
            min(timeit.repeat(lambda: ours.rows_into(q, A, c), number=1000, repeat=args.repeats))
            / 1000
        )
        print(f"\nat one of them, the fastest of {args.repeats} rounds of 1000 calls (pink: 20)")
        for name, t in best.items():
            print(row(name, 1e6 * t, "us"))
        ratio = best["dqlqr GeometryRows.rows_into"] / best["mink CollisionAvoidanceLimit"]
        print(verdict(ratio, 1.0, "ours / mink"))


if __name__ == "__main__":
    main()
