r"""The constraint stage of the closed loop: the controller's ``qdot`` kept within the rows.

Each step of each run, between the pseudo-inverse (and posture term) and the plant
(:mod:`dqlqr.loop.batch`), :meth:`ConstraintStage.apply`:

1. makes the rows for the measured ``q`` (:mod:`dqlqr.constraints.rows`): the box of the
   position, velocity and acceleration limits, and the obstacle rows; records the distances;
2. if the unconstrained ``qdot`` satisfies every row, keeps it as it is (a run that never
   approaches a limit is bit for bit the unconstrained run);
3. else solves the QP of :mod:`dqlqr.constraints.solve` (``method = "qp"``), or, with
   ``method = "scale"``, scales and stops as :meth:`dqlqr.limits.JointLimits.apply` (the
   obstacle rows, if any are violated after that, then go through the QP with the box);
4. lands a joint that rounding would carry past its position limit exactly on it.

**Infeasible rows**, in order of precedence: position limits are never relaxed; an
acceleration bound that contradicts the position or velocity box (a joint too fast to stop
before its limit) gives way to them on that joint; a velocity bound gives way to the position
box (only when the measured ``q`` is already beyond a limit, which a dynamic plant's lag can
cause); obstacle rows that no ``qdot`` in the box satisfies are relaxed by the penalised slack
of :meth:`~dqlqr.constraints.solve.QPSolver.solve_relaxed`. Every such step is counted
(``infeasible_steps``); if even the relaxed QP fails, ``qdot`` is the unconstrained one clipped
into the box. The command is never NaN, and the position box always holds.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.constraints.obstacles import Obstacle
from dqlqr.constraints.rows import (
    AccelerationLimit,
    ObstacleRows,
    PositionLimit,
    Rows,
    VelocityLimit,
)
from dqlqr.constraints.solve import DEFAULT_SOLVER, REGULARISATION, QPSolver
from dqlqr.limits import (
    ACCELERATION,
    OBSTACLE,
    POSITION,
    RELAXED,
    SOLVED,
    VELOCITY,
    JointLimits,
)

Array = NDArray[np.float64]

#: The tolerance (relative to ``1 + |bound|``) within which a row counts as active.
ACTIVE_TOL = 1e-7


class ConstraintStage:
    """The rows of one robot's limits and obstacles, applied to ``m`` runs (module docstring).

    Parameters
    ----------
    robot
        The arm (:class:`dqlqr.robot.Robot`).
    limits
        The ``[limits]`` to enforce (with their ``method``, ``solver``, ``position_gain``,
        ``acceleration``), or None (obstacles only, by the QP of the default solver).
    obstacles
        Planes and spheres; the avoided ones give rows, all give distances.
    m, n1
        The number of runs and of grid rows (records).
    step
        The control step ``tau`` (s).
    """

    def __init__(
        self,
        robot: Any,
        limits: JointLimits | None,
        obstacles: tuple[Obstacle, ...] | list[Obstacle],
        m: int,
        n1: int,
        step: float,
    ) -> None:
        self.limits = limits
        self.step = float(step)
        self.nv = robot.nv
        self.method = limits.method if limits is not None else "qp"
        self.solver_name = limits.solver if limits is not None else DEFAULT_SOLVER
        self.solver = QPSolver(self.solver_name)
        self.position: PositionLimit | None = None
        self.velocity: VelocityLimit | None = None
        self.acceleration: AccelerationLimit | None = None
        if limits is not None:
            if limits.has_position:
                assert limits.lower is not None and limits.upper is not None
                self.position = PositionLimit(
                    limits.lower,
                    limits.upper,
                    limits.position_joints,
                    robot.nv,
                    limits.position_gain,
                )
            if limits.velocity is not None:
                self.velocity = VelocityLimit(limits.velocity)
            if limits.acceleration is not None:
                self.acceleration = AccelerationLimit(limits.acceleration, robot.nv)
        self.obstacles = ObstacleRows(robot, obstacles) if obstacles else None
        self.lam_eye = REGULARISATION * np.eye(robot.nv)
        self.qdot_prev = np.zeros((m, robot.nv))
        P = self.obstacles.n_pairs if self.obstacles is not None else 0
        Pa = self.obstacles.avoided.size if self.obstacles is not None else 0
        self.distances = np.zeros((n1, m, P))
        self.joint_rows = np.zeros((n1, m, robot.nv), dtype=np.int8)
        self.obstacle_rows = np.zeros((n1, m, Pa), dtype=np.int8)
        self.scale = self.method == "scale" and limits is not None

    # ------------------------------------------------------------------ the step

    def apply(
        self, k: int, q: Array, qdot: Array, N: Array, b: Array, flags: NDArray[Any]
    ) -> Array:
        """``qdot (m, nv)`` kept within the rows at step ``k``; ``flags[i]`` gets run ``i``'s
        bits (:data:`dqlqr.limits.POSITION`, ...). ``N (m, 8, nv)``, ``b (m, 8)``: the task
        (``b = -u``)."""
        for i in range(q.shape[0]):
            qdot[i], flags[i] = self._one(k, i, q[i], qdot[i], N[i], b[i])
        return qdot

    def _box(self, q: Array, prev: Array) -> tuple[Array, Array, int]:
        """The bounds ``(lower, upper)`` on ``qdot`` and the relaxed bit (module docstring)."""
        step = self.step
        lo = np.full(self.nv, -np.inf)
        hi = np.full(self.nv, np.inf)
        if self.position is not None:
            lo, hi = self.position.bounds(q, step)
        pos_lo, pos_hi = lo, hi
        if self.velocity is not None:
            vlo, vhi = self.velocity.bounds()
            lo, hi = np.maximum(lo, vlo), np.minimum(hi, vhi)
        relaxed = 0
        if self.acceleration is not None:
            alo, ahi = self.acceleration.bounds(prev, step)
            lo2, hi2 = np.maximum(lo, alo), np.minimum(hi, ahi)
            bad = lo2 > hi2
            if bad.any():  # the acceleration bound gives way on those joints
                lo2[bad], hi2[bad] = lo[bad], hi[bad]
                relaxed = RELAXED
            lo, hi = lo2, hi2
        bad = lo > hi
        if bad.any():  # q beyond a position limit: the velocity bound gives way
            lo[bad], hi[bad] = pos_lo[bad], pos_hi[bad]
            relaxed = RELAXED
        return lo, hi, relaxed

    def _one(self, k: int, i: int, q: Array, qdot: Array, N: Array, b: Array) -> tuple[Array, int]:
        rows: Rows | None = None
        if self.obstacles is not None:
            d, rows = self.obstacles.evaluate(q)
            self.distances[k, i] = d
        prev = self.qdot_prev[i]
        flag = 0
        if self.scale:
            assert self.limits is not None
            qdot, flag = self.limits.apply(q, qdot, self.step)
            if rows is None or not np.any(rows.A.dot(qdot) > rows.c):
                prev[:] = qdot
                return qdot, flag
        lo, hi, relaxed = self._box(q, prev)
        if not (
            np.any(qdot > hi)
            or np.any(qdot < lo)
            or (rows is not None and np.any(rows.A.dot(qdot) > rows.c))
        ):
            prev[:] = qdot
            return qdot, flag | relaxed
        H = N.T.dot(N) + self.lam_eye
        f = -N.T.dot(b)
        A, c = (rows.A, rows.c) if rows is not None else (None, None)
        x = self.solver.solve(H, f, lo, hi, A, c)
        if x is None:
            relaxed = RELAXED
            out = None
            if A is not None and c is not None:
                out = self.solver.solve_relaxed(H, f, lo, hi, A, c)
            x = out[0] if out is not None else qdot
        x = np.minimum(np.maximum(x, lo), hi)
        if self.position is not None:
            x = self.position.land(q, x, self.step)
        flag |= SOLVED | relaxed | self._active(k, i, x, q, lo, hi, rows)
        prev[:] = x
        return x, flag

    def _active(
        self, k: int, i: int, x: Array, q: Array, lo: Array, hi: Array, rows: Rows | None
    ) -> int:
        """Record which rows ``x`` is on; the flag bits of their kinds."""
        bits = np.zeros(self.nv, dtype=np.int8)
        # an infinite bound is never active (inf - inf would say it is)
        on_hi = np.isfinite(hi) & (np.abs(x - hi) <= ACTIVE_TOL * (1.0 + np.abs(hi)))
        on_lo = np.isfinite(lo) & (np.abs(x - lo) <= ACTIVE_TOL * (1.0 + np.abs(lo)))
        on = on_hi | on_lo
        tol = ACTIVE_TOL * (1.0 + np.abs(np.where(on_hi, hi, lo)))
        for kind, limit in (
            (POSITION, self.position.bounds(q, self.step) if self.position else None),
            (VELOCITY, self.velocity.bounds() if self.velocity else None),
            (
                ACCELERATION,
                self.acceleration.bounds(self.qdot_prev[i], self.step)
                if self.acceleration
                else None,
            ),
        ):
            if limit is None:
                continue
            blo, bhi = limit
            hit = on & ((on_hi & (np.abs(hi - bhi) <= tol)) | (on_lo & (np.abs(lo - blo) <= tol)))
            bits[hit] |= kind
        self.joint_rows[k, i] = bits
        flag = int(np.bitwise_or.reduce(bits)) if bits.any() else 0
        if rows is not None and rows.c.size:
            tight = rows.A.dot(x) >= rows.c - ACTIVE_TOL * (1.0 + np.abs(rows.c))
            self.obstacle_rows[k, i] = tight
            if tight.any():
                flag |= OBSTACLE
        return flag

    # ------------------------------------------------------------------ reports

    def records(self, i: int) -> dict[str, NDArray[Any]]:
        """Run ``i``'s per-step records for its trace: ``distances (K, pairs)`` (m),
        ``constraint_joints (K, nv)`` (bits of the active joint rows: 1 velocity, 2 position,
        4 acceleration), ``constraint_obstacles (K, avoided pairs)`` (1: the row is active)."""
        out: dict[str, NDArray[Any]] = {
            "constraint_joints": np.ascontiguousarray(self.joint_rows[:, i])
        }
        if self.obstacles is not None:
            out["distances"] = np.ascontiguousarray(self.distances[:, i])
            out["constraint_obstacles"] = np.ascontiguousarray(self.obstacle_rows[:, i])
        return out

    def report(self, i: int, flags: NDArray[np.int8]) -> dict[str, Any]:
        """``meta["constraints"]`` of run ``i`` (``flags``: its limit flags, K steps)."""
        f = np.asarray(flags[:-1], dtype=np.int64)
        out: dict[str, Any] = {
            "method": self.method,
            "solver": self.solver_name,
            "regularisation": REGULARISATION,
            "position_gain": self.position.gain if self.position is not None else None,
            "acceleration": (
                self.acceleration.acceleration.tolist() if self.acceleration is not None else None
            ),
            "active_steps": int(np.count_nonzero(f & (SOLVED | VELOCITY | POSITION))),
            "infeasible_steps": int(np.count_nonzero(f & RELAXED)),
            "obstacles": [],
            "pairs": [],
        }
        if self.obstacles is not None:
            d = self.distances[:, i]
            out["pairs"] = self.obstacles.labels()
            for j, obs in enumerate(self.obstacles.obstacles):
                cols = [n for n, (o, _, _) in enumerate(self.obstacles.pairs) if o == j]
                out["obstacles"].append(
                    {
                        "name": obs.name,
                        "kind": obs.kind,
                        "margin": obs.margin,
                        "avoid": obs.avoid,
                        "min_distance": float(d[:, cols].min()),
                    }
                )
        return out
