"""Issue 21: the constrained control step against DQ Robotics' ``DQ_ClassicQPController``.

Run: ``python benchmarks/bench_constraints.py [--steps 1500] [--repeats 5]``

The problem: the UR5 from a start pose to a set point 0.3 m away (the K controller, ``k = 10``,
1 ms steps), a wall (plane) and a ball (sphere) in the way, the URDF's position limits with one
joint tightened, velocity limits at half the URDF's. Both sides run the whole closed loop, BLAS on
one thread, in one process, taking turns over ``repeats`` rounds; each step is timed on its own
and a side's cost is the median step of the round, the median over rounds.

- ours, the closed loop's step for one run (what ``Controller.command`` does, with ``N`` kept
  for the stage as the loop keeps it): ``robot.pose_and_jacobian``, the error, the K law,
  ``N = H8-(h_d) C8 J``, the pseudo-inverse, the constraint stage for one arm
  (``ConstraintStage.step_one``: the rows checked, and the QP with the default solver where one
  is violated), ``pin.integrate``. "Active": the median over
  the steps where the stage solved the QP.
- ours, inactive: the same with the obstacles far away and the URDF's limits (the stage checks
  every row every step and never solves), against today's unconstrained step (no stage).
- the peer, as a DQ Robotics user writes it (their VFI example): ``fkm``, ``pose_jacobian``,
  ``translation_jacobian``, the plane and point distance Jacobians (squared for the sphere, as
  their examples), the position and velocity rows, ``set_inequality_constraint``,
  ``compute_setpoint_control_signal`` (C++ kinematics and controller, quadprog in Python).
  Their UR5 is the standard DH table with the base turned by ``Rz(pi)``: its ``fkm`` is checked
  against ours before timing.

Also: each QP backend on the recorded active problems (direct API calls, and daqp through
``qpsolvers``); and, at those problems, DQ Robotics' own objective functions and quadprog solver
(``compute_objective_function_*`` fed our ``N`` and ``b``, their ``DQ_QuadprogSolver``) against our
``qdot``: the objectives agree, so the ``qdot`` must be the same (1e-6).

Targets: active step <= 0.8x the peer's; inactive step <= 1.15x the unconstrained step. Also
printed: the inactive step with joint limits only, and the floor of the active ratio (our
unconstrained step plus the QP call alone, over the peer's step).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from common import machine, pin_blas, row, verdict
from dqlqr import dualquat as dq
from dqlqr.constraints import REGULARISATION, ConstraintStage, Plane, QPSolver, Sphere
from dqlqr.control import ProportionalController
from dqlqr.dualquat import ONE, hminus_c8
from dqlqr.limits import SOLVED, JointLimits
from dqlqr.robot import load_robot

Q0 = np.array([0.1, -1.3, 1.7, -1.8, -1.67, 0.4])
K_GAIN = 10.0
ETA = 10.0
MARGIN = 0.02
TIGHT_JOINT, TIGHT_UPPER = 2, 1.75


def problem(robot: Any) -> dict[str, Any]:
    """The set point, the obstacles and the limits of the module docstring."""
    h0 = robot.pose(Q0)
    p0 = dq.translation(h0)
    target = dq.from_pose(dq.rotation(h0), p0 + np.array([-0.3, 0.05, 0.0]))
    wall = Plane(name="wall", point=p0 + [-0.12, 0, 0], normal=[1, 0, 0], margin=MARGIN, gain=ETA)
    ball = Sphere(name="ball", center=p0 + [-0.08, 0.08, 0.0], radius=0.04, margin=MARGIN, gain=ETA)
    upper = robot.upper_limits.copy()
    upper[TIGHT_JOINT] = TIGHT_UPPER
    return {"target": target, "wall": wall, "ball": ball, "upper": upper}


def our_loop(
    robot: Any, stage: ConstraintStage | None, target: np.ndarray, n: int, step: float
) -> tuple[list[float], list[bool], list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
    """The closed loop of ``n`` steps; per step its time, whether the QP was solved, and
    ``(q, N, b, qdot)`` of the solved steps."""
    pinv = ProportionalController(K_GAIN).pinv
    model = robot.model
    hc = hminus_c8(target)
    q = Q0.copy()
    h = robot.pose(q)
    times, solved, states = [], [], []
    clock = time.perf_counter
    for k in range(n):
        start = clock()
        h, J = robot.pose_and_jacobian(q, side_of=h)
        b = K_GAIN * (ONE - hc.dot(h))  # -u = k e, Eq. (4) e = 1 - h* h_d
        N = hc.dot(J)
        qdot, _ = pinv.solve(N, b)
        flag = 0
        if stage is not None:
            qdot, flag = stage.step_one(k, q, qdot, N, b)
        q_next = pin.integrate(model, q, qdot * step)
        times.append(clock() - start)
        active = bool(flag & SOLVED)
        solved.append(active)
        if active:
            states.append((q, N, b, qdot.copy()))
        q = q_next
    return times, solved, states


def peer_setup(
    robot: Any, prob: dict[str, Any], step: float, vmax: np.ndarray
) -> Callable[[int], list[float]]:
    """DQ Robotics' UR5, ClassicQP controller and VFI rows; returns the loop of ``n`` steps."""
    from dqrobotics import DQ, E_, k_, translation, vec8
    from dqrobotics.robot_control import ControlObjective, DQ_ClassicQPController
    from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH
    from dqrobotics.solvers import DQ_QuadprogSolver
    from dqrobotics.utils import DQ_Geometry

    pi = math.pi
    table = np.array(
        [
            [0.0] * 6,
            [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
            [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
            [pi / 2, 0.0, 0.0, pi / 2, -pi / 2, 0.0],
            [0.0] * 6,
        ]
    )
    peer = DQ_SerialManipulatorDH(table)
    base = math.cos(pi / 2) + k_ * math.sin(pi / 2)
    peer.set_reference_frame(base)
    peer.set_base_frame(base)
    rng = np.random.default_rng(0)
    for q in [Q0, *rng.uniform(-2, 2, (20, 6))]:
        a, b = vec8(peer.fkm(q)), robot.pose(q)
        if min(np.abs(a - b).max(), np.abs(a + b).max()) > 1e-9:
            raise SystemExit(f"DQ Robotics UR5: fkm differs from ours at {q}")
    solver = DQ_QuadprogSolver()  # kept referenced: the controller holds only its C++ side
    ctrl = DQ_ClassicQPController(peer, solver)
    ctrl.set_gain(K_GAIN)
    ctrl.set_damping(REGULARISATION)
    ctrl.set_control_objective(ControlObjective.Pose)
    wall, ball = prob["wall"], prob["ball"]
    n_ = DQ(np.concatenate(([0.0], wall.normal)))
    plane = n_ + E_ * float(wall.normal @ wall.point)
    center = DQ(np.concatenate(([0.0], ball.center)))
    d_safe = (ball.radius + ball.margin) ** 2
    xd = vec8(DQ(prob["target"]))
    lower, upper = robot.lower_limits, prob["upper"]
    eye = np.eye(6)
    W_box = np.vstack((eye, -eye, eye, -eye))

    def loop(n: int) -> list[float]:
        q = Q0.copy()
        times = []
        clock = time.perf_counter
        for _ in range(n):
            start = clock()
            x = peer.fkm(q)
            J = peer.pose_jacobian(q)
            t = translation(x)
            Jt = DQ_Kinematics.translation_jacobian(J, x)
            J_plane = DQ_Kinematics.point_to_plane_distance_jacobian(Jt, t, plane)
            d_plane = DQ_Geometry.point_to_plane_distance(t, plane)
            J_ball = DQ_Kinematics.point_to_point_distance_jacobian(Jt, t, center)
            D_ball = DQ_Geometry.point_to_point_squared_distance(t, center)
            W = np.vstack((-J_plane, -J_ball, W_box))
            w = np.concatenate(
                (
                    [ETA * (d_plane - wall.margin), ETA * (D_ball - d_safe)],
                    (upper - q) / step,
                    (q - lower) / step,
                    vmax,
                    vmax,
                )
            )
            ctrl.set_inequality_constraint(W, w)
            u = ctrl.compute_setpoint_control_signal(q, xd)
            q = q + u * step
            times.append(clock() - start)
        return times

    loop.controller = ctrl  # type: ignore[attr-defined]
    loop.solver = solver  # type: ignore[attr-defined]
    return loop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    n, step = args.steps, 0.001

    with pin_blas():
        robot = load_robot("ur5")
        prob = problem(robot)
        vmax = robot.velocity_limits * 0.5
        active_limits = JointLimits.from_robot(robot, upper=prob["upper"], velocity_scale=0.5)
        far = [
            Plane(name="far", point=[0, 0, -2.0], normal=[0, 0, 1], margin=MARGIN),
            Sphere(name="far ball", center=[3.0, 3.0, 3.0], radius=0.1, margin=MARGIN),
        ]
        inactive_limits = JointLimits.from_robot(robot, velocity_scale=4.0)  # never reached
        obstacles = [prob["wall"], prob["ball"]]

        def stage(limits: JointLimits, obs: list[Any]) -> ConstraintStage:
            return ConstraintStage(robot, limits, obs, 1, n, step)

        peer_loop = peer_setup(robot, prob, step, vmax)
        target = prob["target"]
        rounds: dict[str, list[float]] = {
            "free": [],
            "inactive": [],
            "inactive_limits": [],
            "active": [],
            "peer": [],
        }
        active_share: list[float] = []
        states: list[Any] = []
        for r in range(args.repeats + 1):  # round 0 warms up
            t_free, _, _ = our_loop(robot, None, target, n, step)
            t_in, s_in, _ = our_loop(robot, stage(inactive_limits, far), target, n, step)
            t_lim, _, _ = our_loop(robot, stage(inactive_limits, []), target, n, step)
            t_act, s_act, st_act = our_loop(robot, stage(active_limits, obstacles), target, n, step)
            t_peer = peer_loop(n)
            if any(s_in):
                raise SystemExit("the inactive problem solved a QP: move the obstacles farther")
            if r == 0:
                states = st_act
                continue
            rounds["free"].append(statistics.median(t_free))
            rounds["inactive"].append(statistics.median(t_in))
            rounds["inactive_limits"].append(statistics.median(t_lim))
            rounds["active"].append(
                statistics.median([t for t, s in zip(t_act, s_act, strict=True) if s])
            )
            rounds["peer"].append(statistics.median(t_peer))
            active_share.append(sum(s_act) / n)

        # the solvers on the recorded active problems, taking turns
        st = stage(active_limits, obstacles)
        problems = [st.problem(q, N, b) for q, N, b, _ in states[:: max(1, len(states) // 200)]]
        solvers = {name: QPSolver(name) for name in ("daqp", "quadprog", "proxqp")}
        import qpsolvers

        def through_qpsolvers(P: Any) -> Any:
            H, f, lo, hi, A, c = P
            return qpsolvers.solve_qp(H, f, G=A, h=c, lb=lo, ub=hi, solver="daqp")

        calls: dict[str, Callable[[Any], Any]] = {
            name: (lambda P, s=s: s.solve(*P)) for name, s in solvers.items()
        }
        calls["daqp via qpsolvers"] = through_qpsolvers
        solver_times: dict[str, list[float]] = {name: [] for name in calls}
        for _ in range(args.repeats):
            for name, fn in calls.items():
                start = time.perf_counter()
                for P in problems:
                    fn(P)
                solver_times[name].append((time.perf_counter() - start) / len(problems))
        # agreement with DQ Robotics' objective and solver where the objectives agree
        ctrl, their_solver = peer_loop.controller, peer_loop.solver  # type: ignore[attr-defined]
        ctrl.set_gain(1.0)
        worst = 0.0
        for (_, N, b, x), P in zip(states[:: max(1, len(states) // 200)], problems, strict=True):
            H_theirs = ctrl.compute_objective_function_symmetric_matrix(N, -b)
            f_theirs = ctrl.compute_objective_function_linear_component(N, -b)
            _, _, lo, hi, A, c = P
            eye = np.eye(6)
            W = np.vstack((eye, -eye, A))
            w = np.concatenate((hi, -lo, c))
            finite = np.isfinite(w)
            y = their_solver.solve_quadratic_program(
                H_theirs, f_theirs, W[finite], w[finite], None, None
            )
            worst = max(worst, float(np.abs(np.asarray(y).ravel() - x).max()))

    us = {name: statistics.median(v) * 1e6 for name, v in rounds.items()}
    print(machine())
    print(
        f"UR5, set point 0.3 m away behind a wall and past a ball, {n} steps x {args.repeats} "
        f"rounds, BLAS 1 thread, taking turns; QP solved at {statistics.median(active_share):.0%} "
        "of the constrained run's steps"
    )
    print(row("unconstrained step (pose, J, command, integrate)", us["free"], "us"))
    print(row("constraints on, inactive (rows checked, no QP)", us["inactive"], "us"))
    print(row("  the same, joint limits only (no obstacles)", us["inactive_limits"], "us"))
    print(row("constraints on, active (QP solved, daqp)", us["active"], "us"))
    print(row("DQ Robotics ClassicQP step (quadprog), same rows", us["peer"], "us"))
    for name, ts in solver_times.items():
        print(row(f"QP alone on the active problems: {name}", statistics.median(ts) * 1e6, "us"))
    print(
        f"DQ Robotics objective + quadprog against our qdot at {len(problems)} active steps: "
        f"max |difference| {worst:.2e} (target <= 1e-6)"
    )
    ratio_active = statistics.median(
        [a / p for a, p in zip(rounds["active"], rounds["peer"], strict=True)]
    )
    ratio_inactive = statistics.median(
        [a / p for a, p in zip(rounds["inactive"], rounds["free"], strict=True)]
    )
    print(verdict(ratio_active, 0.8, "active constrained step vs DQ Robotics ClassicQP"))
    print(verdict(ratio_inactive, 1.15, "inactive constrained step vs the unconstrained step"))
    ratio_limits = statistics.median(
        [a / p for a, p in zip(rounds["inactive_limits"], rounds["free"], strict=True)]
    )
    print(f"  joint limits only: ratio {ratio_limits:.3f}")
    floor = (us["free"] + statistics.median(solver_times["daqp"]) * 1e6) / us["peer"]
    print(
        f"floor of the active ratio: (unconstrained step + daqp alone) / peer = {floor:.3f}, "
        f"of which the unconstrained step {us['free'] / us['peer']:.3f}"
    )


if __name__ == "__main__":
    main()
