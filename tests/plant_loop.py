"""A per-step closed loop through a plant (test and benchmark helper, until the batched loop
takes ``plant=``): the public ``Controller.command`` and ``Robot.pose_and_jacobian`` per run."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dqlqr.control import Controller
from dqlqr.plant import Plant
from dqlqr.robot import Robot
from dqlqr.simulate import reference_sign, time_grid
from dqlqr.trajectory import Trajectory


def run_plant(
    robot: Robot,
    q0: np.ndarray,
    trajectory: Trajectory,
    controllers: Sequence[Controller],
    horizon: float,
    step: float,
    plant: Plant,
) -> dict[str, Any]:
    """``m`` runs: ``Q = plant.measured()``, ``qdot_i = controller_i(h(Q_i), J(Q_i))``,
    ``plant.apply(Qdot, step)``; returns ``e, u, qdot, q`` (m, K, ...) and the plant's records."""
    t = time_grid(horizon, step)
    n = len(t) - 1
    m = len(controllers)
    q0 = np.broadcast_to(np.asarray(q0, dtype=np.float64), (m, robot.nq)).copy()
    h_d, dh_d = trajectory.sample(t)
    signs = [reference_sign(robot.pose(qi), h_d[0], dh_d[0]) for qi in q0]
    for c in controllers:
        c.check_grid(n, step)
    plant.start(robot, q0, step, n)
    e = np.empty((m, n + 1, 8))
    u = np.empty((m, n + 1, 8))
    qd = np.empty((m, n + 1, robot.nv))
    qs = np.empty((m, n + 1, robot.nq))
    h_prev = [robot.pose(qi) for qi in q0]
    for k in range(n + 1):
        Q = plant.measured()
        Qdot = np.empty((m, robot.nv))
        for i, c in enumerate(controllers):
            h, J = robot.pose_and_jacobian(Q[i])
            if np.dot(h[:4], h_prev[i][:4]) < 0:
                h, J = -h, -J
            h_prev[i] = h
            cmd = c.command(k, h, J, signs[i] * h_d[k], signs[i] * dh_d[k])
            Qdot[i], e[i, k], u[i, k] = cmd.qdot, cmd.e, cmd.u
        qd[:, k], qs[:, k] = Qdot, Q
        if k < n:
            plant.apply(Qdot, step)
    records = plant.records() if hasattr(plant, "records") else {}
    return {"t": t, "e": e, "u": u, "qdot": qd, "q": qs, **records}


def table_metrics(out: dict[str, Any], i: int = 0) -> tuple[float, float]:
    """Table I's Err. and Vel. of run ``i`` (Riemann sums over ``[0, t_f)``)."""
    tau = float(out["t"][1] - out["t"][0])
    err = float(np.sum(np.linalg.norm(out["e"][i, :-1], axis=1)) * tau)
    vel = float(np.sum(np.linalg.norm(out["u"][i, :-1], axis=1)) * tau)
    return err, vel
