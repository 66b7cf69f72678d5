"""Issue 21, point 4: the side-by-side table of docs/howto/constraints.md.

Run: ``python benchmarks/table_constraints.py``

Two arms (UR5, Panda), each tracking a circle of radius 0.1 m (turning back and forth by 0.3
rad: the tests' ``wobble`` of ``tests/reference_motion.py``) from its start, 1 s at 1 ms, K+FF
(``k = 20``). A wall (plane, normal +x, margin 2 cm) stands 5.6 cm inside the circle's far side,
and the joint that travels furthest has a limit at half its travel. Three runs each:
unconstrained, ``method = "scale"``, ``method = "qp"`` (velocity limits the URDF's). Per run:
Err. and Vel. (Table I), the worst limit crossing (position, rad; velocity, relative), the
smallest wall distance (recomputed from the trace's q by Pinocchio); the step times are
``benchmarks/bench_constraints.py``'s. Then, at the qp run's active steps, DQ Robotics'
``DQ_ClassicQPController`` objective (``compute_objective_function_*`` fed our ``N``, ``b``,
damping lambda) and its ``DQ_QuadprogSolver`` on the same rows: the largest ``|qdot_theirs -
qdot_ours|``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from common import machine, pin_blas
from dqlqr import dualquat as dq
from dqlqr.constraints import REGULARISATION, ConstraintStage, Plane
from dqlqr.control import FeedforwardController
from dqlqr.limits import SOLVED, JointLimits
from dqlqr.loop import simulate
from dqlqr.robot import load_robot
from reference_motion import wobble

STARTS = {
    "ur5": np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.3]),
    "panda": np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
}
HORIZON, STEP, MARGIN = 1.0, 1e-3, 0.02


def tool_points(robot: Any, q: np.ndarray) -> np.ndarray:
    model, data = robot.model, robot.model.createData()
    out = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        out.append(data.oMf[robot.frame_id].translation.copy())
    return np.array(out)


def their_qdot(
    ctrl: Any, solver: Any, stage: ConstraintStage, trace: Any, k: int, robot: Any
) -> np.ndarray:
    q, b = trace.q[k], -trace.u[k]
    _, J = robot.pose_and_jacobian(q, side_of=trace.h[k])
    N = dq.hminus(trace.h_d[k]) @ dq.C8 @ J
    _, _, lo, hi, A, c = stage.problem(q, N, b)
    H = ctrl.compute_objective_function_symmetric_matrix(N, -b)
    f = ctrl.compute_objective_function_linear_component(N, -b)
    eye = np.eye(robot.nv)
    W = np.vstack((eye, -eye, *(() if A is None else (A,))))
    w = np.concatenate((hi, -lo, *(() if c is None else (c,))))
    keep = np.isfinite(w)
    return np.asarray(solver.solve_quadratic_program(H, f, W[keep], w[keep], None, None)).ravel()


def main() -> None:
    from dqrobotics.robot_control import DQ_ClassicQPController
    from dqrobotics.robot_modeling import DQ_SerialManipulatorDH
    from dqrobotics.solvers import DQ_QuadprogSolver

    print(machine())
    solver = DQ_QuadprogSolver()  # kept referenced: a controller holds only its C++ side
    print(
        "| arm | run | Err. | Vel. | worst position crossing (rad) | worst speed / limit | "
        "smallest wall distance (m) |"
    )
    print("|---|---|---|---|---|---|---|")
    with pin_blas():
        for name, target in STARTS.items():
            robot = load_robot(name)
            h = robot.pose(target)
            p0 = dq.translation(h)
            ref = wobble(h[:4], p0)
            q0 = target + 0.05
            ctrl_law = FeedforwardController(20.0)
            free = simulate(robot, q0, ref, ctrl_law, HORIZON, STEP)
            wall = Plane(name="wall", point=p0 + [-0.2 + 0.056, 0, 0], normal=[1, 0, 0],
                         margin=MARGIN)  # fmt: skip
            j = int(np.argmax(np.ptp(free.q, axis=0)))
            upper, lower = robot.upper_limits.copy(), robot.lower_limits.copy()
            if free.q[:, j].max() - q0[j] > q0[j] - free.q[:, j].min():
                upper[j] = q0[j] + 0.5 * (free.q[:, j].max() - q0[j])
            else:
                lower[j] = q0[j] - 0.5 * (q0[j] - free.q[:, j].min())
            runs = {"unconstrained": ({}, free)}
            for method in ("scale", "qp"):
                limits = JointLimits.from_robot(robot, upper=upper, lower=lower, method=method)
                trace = simulate(robot, q0, ref, ctrl_law, HORIZON, STEP, limits=limits,
                                 obstacles=[wall])  # fmt: skip
                runs[method] = ({"limits": limits}, trace)
            vmax = robot.velocity_limits
            for run, (_, trace) in runs.items():
                m = trace.meta["metrics"]
                cross = max(float((trace.q - upper).max()), float((lower - trace.q).max()), 0.0)
                speed = float((np.abs(trace.qdot[:-1]) / vmax).max())
                d = wall.distance(tool_points(robot, trace.q), 0.0).min()
                print(f"| {name} | {run} | {m['error']:.4f} | {m['velocity']:.3f} | {cross:.3g} | "
                      f"{speed:.3f} | {d:.4f} |")  # fmt: skip
            # the objective functions only need a robot of nv joints (its kinematics unused)
            dh = DQ_SerialManipulatorDH(np.zeros((5, robot.nv)))
            ctrl = DQ_ClassicQPController(dh, solver)
            ctrl.set_gain(1.0)
            ctrl.set_damping(REGULARISATION)
            info, trace = runs["qp"]
            stage = ConstraintStage(robot, info["limits"], [wall], 1, trace.t.size, STEP)
            active = np.flatnonzero(trace.limit_flags[:-1] & SOLVED)
            worst = max(
                float(
                    np.abs(
                        their_qdot(ctrl, solver, stage, trace, int(k), robot) - trace.qdot[k]
                    ).max()
                )
                for k in active
            )
            print(f"|  | {name}: DQ Robotics ClassicQP objective + quadprog at the {active.size} "
                  f"active steps: max abs(qdot difference) {worst:.1e} | | | | | |")  # fmt: skip


if __name__ == "__main__":
    main()
