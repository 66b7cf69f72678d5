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

import math
from operator import gt, le, sub
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.constraints.obstacles import Obstacle
from dqlqr.constraints.rows import (
    AccelerationLimit,
    ObstacleRows,
    PositionLimit,
    VelocityLimit,
)
from dqlqr.constraints.solve import DEFAULT_SOLVER, REGULARISATION, QPProblem, QPSolver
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
#: A bound of this size or more is none (daqp's convention).
_NONE = 1e30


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

    Notes
    -----
    **Speed.** Every step checks every row; a step where all hold must cost little next to the
    control step itself (``benchmarks/bench_constraints.py``: at most 1.15x the unconstrained
    step). So the check runs on Python floats (a handful of joints cost less so than as numpy
    calls), and an obstacle row is first tested against a bound that needs no Jacobian,
    ``|J_d qdot| <= reach |qdot|`` (:meth:`ObstacleRows.surely_hold`); the exact rows, with
    Pinocchio's Jacobians, are made only when that bound does not settle it. Which rows were
    active is worked out once after the run (:meth:`finish`), from the recorded ``q`` and
    ``qdot``.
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
        self.avoids = self.obstacles is not None and self.obstacles.avoided.size > 0
        self.lam_eye = REGULARISATION * np.eye(robot.nv)
        self.qdot_prev = np.zeros((m, robot.nv))  # for the acceleration rows
        P = self.obstacles.n_pairs if self.obstacles is not None else 0
        Pa = self.obstacles.avoided.size if self.obstacles is not None else 0
        self.distances = np.zeros((n1, m, P))
        self.joint_rows = np.zeros((n1, m, robot.nv), dtype=np.int8)
        self.obstacle_rows = np.zeros((n1, m, Pa), dtype=np.int8)
        self.scale = self.method == "scale" and limits is not None
        self.crossing = np.zeros(m)  # per run, the largest position crossing (:meth:`finish`)
        # per run, a configuration where every row held: (q, its smallest distance to a
        # position limit, its obstacle distances), for :meth:`_surely_hold`
        self._ref: list[tuple[list[float], float, list[tuple[float, float, float]]] | None] = [
            None
        ] * m
        # the check's constants as floats (class notes)
        pos = self.position
        self._pos = (
            [
                (int(iq), int(iv), float(lo), float(hi))
                for iq, iv, lo, hi in zip(pos.idx_q, pos.idx_v, pos.lower, pos.upper, strict=True)
            ]
            if pos is not None
            else []
        )
        self._g = pos.gain / self.step if pos is not None else 1.0
        self._vmax = self.velocity.upper.tolist() if self.velocity is not None else None
        self._top = self._vmax if self._vmax is not None else [math.inf] * robot.nv
        self._vmin = min(self._top)
        # every joint one coordinate, q the joint angles: one fused pass (:meth:`_joints_hold`)
        self._fused = robot.nq == robot.nv and all(
            j.nq == 1 and j.nv == 1 for j in list(robot.model.joints)[1:]
        )
        self._lo, self._hi = [-math.inf] * robot.nv, [math.inf] * robot.nv
        for _, iv, low, top in self._pos:
            self._lo[iv], self._hi[iv] = low, top
        self._da = (
            (self.acceleration.acceleration * self.step).tolist()
            if self.acceleration is not None
            else None
        )
        # the bounds of :meth:`_surely_hold` need q to be the joint angles, and no rows that
        # depend on the step before (acceleration) or come after the scaling
        self._quick = self._fused and self._da is None and not self.scale
        # every joint one coordinate with both position limits: the box in two passes
        self._full_box = self._fused and len(self._pos) == robot.nv
        self._neg_top = [-v for v in self._top]
        # the QP's arrays, written in place each solved step (the rows where they are made)
        # per run (a solver's workspace in it follows that run's steps alone), made when
        # first solved
        self._qps: list[QPProblem | None] = [None] * m
        # the QP's obstacle rows: coal's pairs have two each (ObstacleRows.n_rows)
        self._Pa = self.obstacles.n_rows if self.obstacles is not None else 0
        # far from every position limit (each joint more than 2 qdot_max,i tau / gamma inside
        # both), the box is the velocity box alone, exactly: (q_max,i - q_i) gamma / tau >=
        # 2 qdot_max,i (1 - 3 eps) > qdot_max,i, and the next sample stays inside, so nothing
        # lands on a limit; the common solved step then neither makes nor writes the box
        self._velocity_box = (
            self._full_box
            and self._vmax is not None
            and self._da is None
            and all(map(math.isfinite, self._vmax))
        )
        self._far = [
            (low + 2.0 * v / self._g, top - 2.0 * v / self._g)
            for low, top, v in zip(self._lo, self._hi, self._top, strict=True)
        ]
        # per run, whether its problem's stacked bounds hold the velocity box now
        self._box_is_velocity = [False] * m

    # ------------------------------------------------------------------ the step

    def apply(
        self,
        k: int,
        q: Array,
        qdot: Array,
        N: Array,
        b: Array,
        flags: NDArray[Any],
        posture: Array | None = None,
    ) -> Array:
        """``qdot (m, nv)`` kept within the rows at step ``k`` (changed in place where a row
        was violated); ``flags[i]`` gets run ``i``'s bits (:data:`dqlqr.limits.SOLVED`, ...)
        where that happened. ``N (m, 8, nv)``, ``b (m, 8)``: the task (``b = -u``);
        ``posture (m, nv)``: the null-space posture velocities in ``qdot``, kept by the QP
        (:meth:`objective`), or None."""
        Q, V = q.tolist(), qdot.tolist()
        for i in range(len(Q)):
            p = posture[i] if posture is not None else None
            out = self._one(k, i, Q[i], V[i], q, qdot, N, b, True, posture=p)
            if out is not None:
                qdot[i], flags[i] = out
        return qdot

    def step_one(
        self,
        k: int,
        q: Array,
        qdot: Array,
        N: Array,
        b: Array,
        run: int = 0,
        posture: Array | None = None,
    ) -> tuple[Array, int]:
        """:meth:`apply` for one run (a real-time loop's arm): ``q (nq,)``, ``qdot (nv,)``,
        ``N (8, nv)``, ``b (8,)``, ``posture (nv,)`` or None; returns ``(qdot, flag bits)``,
        ``qdot`` itself (and 0) when it satisfies every row."""
        ql, vl = q.tolist(), qdot.tolist()
        if self._quick:  # the common step, without a call more
            ref = self._ref[run]
            if ref is not None and self._surely_hold(ref, ql, vl):
                return qdot, 0
        out = self._one(k, run, ql, vl, q, qdot, N, b, False, checked=True, posture=posture)
        return (qdot, 0) if out is None else out

    def _joints_hold(
        self, ql: list[float], vl: list[float], prev: list[float]
    ) -> tuple[bool, float]:
        """``(hold, speed)``: whether ``qdot`` satisfies the position, velocity and acceleration
        rows (the same float operations as :meth:`PositionLimit.bounds`, ...), and
        ``sum |qdot_i|`` (for :meth:`ObstacleRows.surely_hold`)."""
        g = self._g
        if self._fused:  # every joint one coordinate: one pass (the common arm)
            for x, v, lo, hi, top in zip(ql, vl, self._lo, self._hi, self._top, strict=True):
                if v > top or v < -top or v > (hi - x) * g or v < (lo - x) * g:
                    return False, 0.0
        else:
            for v, top in zip(vl, self._top, strict=True):
                if v > top or v < -top:
                    return False, 0.0
            for iq, iv, lo, hi in self._pos:
                x, v = ql[iq], vl[iv]
                if v > (hi - x) * g or v < (lo - x) * g:
                    return False, 0.0
        if self._da is not None:
            for v, p, da in zip(vl, prev, self._da, strict=True):
                if v > p + da or v < p - da:
                    return False, 0.0
        return True, sum(map(abs, vl))

    def objective(
        self,
        N: Array,
        b: Array,
        out: tuple[Array, Array] | None = None,
        posture: Array | None = None,
    ) -> tuple[Array, Array]:
        """``(H, f)`` of :mod:`dqlqr.constraints.solve`: ``N'N + lambda I`` and ``-N'b - lambda
        p`` (into ``out``, two arrays ``(nv, nv)`` and ``(nv,)``, if given), ``p`` the posture's
        null-space velocity (zero if None)."""
        if out is None:
            H, f = N.T.dot(N), N.T.dot(b)
        else:
            H, f = out
            np.dot(N.T, N, out=H)
            np.dot(N.T, b, out=f)
        H += self.lam_eye
        np.negative(f, out=f)
        if posture is not None:
            f -= REGULARISATION * posture
        return H, f

    def problem(
        self,
        q: Array,
        N: Array,
        b: Array,
        qdot_prev: Array | None = None,
        posture: Array | None = None,
    ) -> tuple[Array, Array, Array, Array, Array | None, Array | None]:
        """The QP of one step: ``(H, f, lower, upper, A, c)`` at ``q`` (``A``, ``c`` None
        without avoided obstacles; infinite bounds where none); ``qdot_prev`` for the
        acceleration rows (zeros), ``posture`` the posture's velocity (:meth:`objective`)."""
        prev = [0.0] * self.nv if qdot_prev is None else qdot_prev.tolist()
        lo, hi, _ = self._box(q.tolist(), prev)
        low, top = np.array(lo), np.array(hi)
        low[low <= -_NONE], top[top >= _NONE] = -np.inf, np.inf
        rows = self.obstacles.evaluate(q)[1] if self.avoids and self.obstacles else None
        H, f = self.objective(N, b, posture=posture)
        if rows is None:
            return H, f, low, top, None, None
        return H, f, low, top, rows.A, rows.c

    def _box(
        self, ql: list[float], prev: list[float], near: list[int] | None = None
    ) -> tuple[list[float], list[float], int]:
        """The bounds ``(lower, upper)`` on ``qdot`` (floats, ``-+1e30`` where none) and the
        relaxed bit (module docstring); the same float operations as the rows' classes.

        ``near``: with the velocity box (``_velocity_box``), the joints near a position limit;
        the others' bounds are their velocity limits exactly (``__init__``), so only these are
        made."""
        nv = self.nv
        g = self._g
        if near is not None:  # the velocity box, and the position rows of the joints near
            lo, hi = self._neg_top[:], self._vmax[:]  # type: ignore[index]
            relaxed = 0
            for j in near:
                x = ql[j]
                pl, ph = (self._lo[j] - x) * g, (self._hi[j] - x) * g
                a, b = max(pl, lo[j]), min(ph, hi[j])
                if a > b:  # q beyond a position limit: the velocity bound gives way
                    a, b, relaxed = pl, ph, RELAXED
                lo[j], hi[j] = a, b
            return lo, hi, relaxed
        if self._full_box:  # the common arm: a pass per side, no index
            pos_lo = [(low - x) * g for x, low in zip(ql, self._lo, strict=True)]
            pos_hi = [(top - x) * g for x, top in zip(ql, self._hi, strict=True)]
        else:
            pos_lo, pos_hi = [-_NONE] * nv, [_NONE] * nv
            for iq, iv, low, top in self._pos:
                x = ql[iq]
                pos_lo[iv], pos_hi[iv] = (low - x) * g, (top - x) * g
        if self._vmax is not None:
            lo = list(map(max, pos_lo, self._neg_top))
            hi = list(map(min, pos_hi, self._vmax))
        else:
            lo, hi = pos_lo[:], pos_hi[:]
        relaxed = 0
        if self._da is not None:
            for j, (p, da) in enumerate(zip(prev, self._da, strict=True)):
                a, b = max(lo[j], p - da), min(hi[j], p + da)
                if a > b:  # the acceleration bound gives way on this joint
                    relaxed = RELAXED
                else:
                    lo[j], hi[j] = a, b
        if any(map(gt, lo, hi)):
            for j in range(nv):
                if lo[j] > hi[j]:  # q beyond a position limit: the velocity bound gives way
                    lo[j], hi[j] = pos_lo[j], pos_hi[j]
                    relaxed = RELAXED
        return lo, hi, relaxed

    def _one(
        self,
        k: int,
        i: int,
        ql: list[float],
        vl: list[float],
        q: Array,
        qdot: Array,
        N: Array,
        b: Array,
        batched: bool,
        checked: bool = False,
        posture: Array | None = None,
    ) -> tuple[Array, int] | None:
        """Run ``i`` at step ``k`` (``ql``, ``vl``: its ``q`` and ``qdot`` as floats; ``q``,
        ``qdot``, ``N``, ``b`` the batch's arrays if ``batched``, else run ``i``'s own;
        ``checked``: :meth:`_surely_hold` was asked already): None if ``qdot`` satisfies every
        row (it is used as it is), else ``(qdot, flag bits)``."""
        flag = 0
        if batched:  # the run's rows of the batch's arrays
            q, qdot, N, b = q[i], qdot[i], N[i], b[i]
        x0 = qdot
        if self.scale:
            assert self.limits is not None
            x0, flag = self.limits.apply(q, x0, self.step)
            vl = x0.tolist()
        if self._quick and not checked:
            ref = self._ref[i]
            if ref is not None and self._surely_hold(ref, ql, vl):
                return None
        prev = self.qdot_prev[i].tolist() if self._da is not None else vl
        hold, speed = self._joints_hold(ql, vl, prev)
        hold = hold or self.scale
        qp = self._qps[i]
        if qp is None:
            qp = self._qps[i] = QPProblem(self.nv, self._Pa)
            self._box_is_velocity[i] = False
        A, c = qp.A, qp.c  # the rows, made below where they are needed
        d: list[float] | None = None
        if self.avoids:
            assert self.obstacles is not None
            if hold:
                d = self.obstacles.distances(q, run=i)
                if not self.obstacles.surely_hold(d, speed):  # not settled: the exact rows
                    self.obstacles.rows_into(q, A, c, run=(i, k))
                    hold = not (A.dot(x0) > c).any()
            else:
                self.obstacles.rows_into(q, A, c, run=(i, k))
        if hold and self._quick:
            slack = min(min(map(sub, self._hi, ql)), min(map(sub, ql, self._lo)))
            self._ref[i] = self._reference(ql, slack, d)
        if hold:
            if self._da is not None:
                self.qdot_prev[i] = x0
            return (x0, flag) if flag else None
        # the QP, on the stage's buffers: the box first in the stacked bounds, then the rows
        box_lower, box_upper = qp.box_lower, qp.box_upper
        joints = (
            [j for j, (x, (a, z)) in enumerate(zip(ql, self._far, strict=True)) if not a < x < z]
            if self._velocity_box
            else None
        )
        near = joints is None or len(joints) > 0
        if near:
            lo, hi, relaxed = self._box(ql, prev, joints)
            box_lower[:], box_upper[:] = lo, hi
            self._box_is_velocity[i] = False
        else:
            relaxed = 0
            if not self._box_is_velocity[i]:
                box_lower[:], box_upper[:] = self._neg_top, self._vmax
                self._box_is_velocity[i] = True
        H, f = self.objective(N, b, (qp.H, qp.f), posture)
        x = self.solver.solve_problem(qp)
        if x is None:
            relaxed = RELAXED
            out = None
            if self.avoids:
                out = self.solver.solve_relaxed(H, f, box_lower.copy(), box_upper.copy(), A, c)
            x = out[0] if out is not None else x0.copy()
        # into the box (a solver's tolerance), then landed exactly on a position limit
        np.maximum(x, box_lower, out=x)
        np.minimum(x, box_upper, out=x)
        if near and self.position is not None:
            x = np.array(self.position.land(ql, x.tolist(), self.step))
        if self._da is not None:
            self.qdot_prev[i] = x
        # a row is near: the next step's bounds from the reference would fail too, and cost
        self._ref[i] = None
        return x, flag | SOLVED | relaxed

    def _reference(
        self, ql: list[float], slack: float, d: list[float] | None
    ) -> tuple[list[float], float, list[tuple[float, float, float]]]:
        """What :meth:`_surely_hold` compares against: the configuration ``q_e`` where every
        row held, its smallest distance to a position limit and per avoided row ``(R / eta, R,
        d - margin)`` (:meth:`ObstacleRows.bounds`)."""
        rows = [] if d is None or self.obstacles is None else self.obstacles.bounds(d)
        return ql, slack, rows

    def _surely_hold(
        self,
        ref: tuple[list[float], float, list[tuple[float, float, float]]],
        ql: list[float],
        vl: list[float],
    ) -> bool:
        """Whether every row surely holds, by bounds from the reference ``ref`` of
        :meth:`_reference` (a configuration ``q_e`` where every row held) and the joints' way
        since, ``moved = sum |q_i - q_e,i|``, with ``speed = sum |qdot_i|`` (at least the
        fastest joint's speed): a position row holds if ``speed <= gamma (slack - moved) /
        tau``, an obstacle row if ``R speed <= eta (d - R moved - margin)``
        (:meth:`ObstacleRows.surely_hold`), the velocity rows if ``speed`` is below the smallest
        limit, else joint by joint. Builtins over the joints, no Python loop over them: the step
        where nothing is near stays cheap (class notes).
        """
        qe, slack, rows = ref
        speed = sum(map(abs, vl))
        if speed > self._vmin and not all(map(le, map(abs, vl), self._top)):
            return False
        moved = sum(map(abs, map(sub, ql, qe)))
        if speed > self._g * (slack - moved):
            return False
        # ObstacleRows.hold_by, inlined: a call more is 1% of the inactive step (its 1.15 bar)
        for a, top, room in rows:
            if not a * speed + top * moved <= room:  # "not <=": NaN must not pass
                return False
        return True

    # ------------------------------------------------------------------ after the run

    def finish(self, q: Array, qdot: Array, flags: NDArray[Any]) -> None:
        """Which rows were active at each step where the QP was solved, from the recorded
        ``q (K, m, nq)`` and ``qdot (K, m, nv)``: the records of :meth:`records` and the flag
        bits of their kinds (:data:`~dqlqr.limits.POSITION`, ...) in ``flags (m, K)``."""
        zero = np.zeros(self.nv)
        if self.position is not None:  # how far a measured q went past a limit (a lagging plant)
            x = q[:, :, self.position.idx_q]
            past = np.maximum(x - self.position.upper, self.position.lower - x)
            self.crossing = np.maximum(past.max(axis=(0, 2)), 0.0)
        if self.obstacles is not None:
            for k in range(q.shape[0]):
                for i in range(q.shape[1]):
                    # coal's distances of every pair, beyond detection too: the reports'
                    self.distances[k, i] = self.obstacles.distances(q[k, i], exact=True)
        for i in range(q.shape[1]):
            for k in np.flatnonzero(flags[i] & SOLVED).tolist():
                prev = qdot[k - 1, i] if k > 0 else zero
                flags[i, k] |= self._active(k, i, qdot[k, i], q[k, i], prev)

    def _active(self, k: int, i: int, x: Array, q: Array, prev: Array) -> int:
        """Record which rows ``x`` is on at ``q``; the flag bits of their kinds."""
        bits = np.zeros(self.nv, dtype=np.int8)
        for kind, limit in (
            (POSITION, self.position.bounds(q, self.step) if self.position else None),
            (VELOCITY, self.velocity.bounds() if self.velocity else None),
            (
                ACCELERATION,
                self.acceleration.bounds(prev, self.step) if self.acceleration else None,
            ),
        ):
            if limit is None:
                continue
            blo, bhi = limit
            # an infinite bound is never active (inf - inf would say it is)
            on_hi = np.isfinite(bhi) & (np.abs(x - bhi) <= ACTIVE_TOL * (1.0 + np.abs(bhi)))
            on_lo = np.isfinite(blo) & (np.abs(x - blo) <= ACTIVE_TOL * (1.0 + np.abs(blo)))
            bits[on_hi | on_lo] |= kind
        self.joint_rows[k, i] = bits
        flag = int(np.bitwise_or.reduce(bits)) if bits.any() else 0
        if self.avoids:
            assert self.obstacles is not None
            rows = self.obstacles.evaluate(q)[1]
            assert rows is not None
            tight = rows.A.dot(x) >= rows.c - ACTIVE_TOL * (1.0 + np.abs(rows.c))
            self.obstacle_rows[k, i] = tight[: self.obstacle_rows.shape[2]]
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
        """``meta["constraints"]`` of run ``i`` (``flags``: its limit flags, one per command;
        the offline loop's final row, a command never applied, flags nothing): the counts are
        those of the trace's ``limit_flags``."""
        f = np.asarray(flags, dtype=np.int64)
        out: dict[str, Any] = {
            "method": self.method,
            "solver": self.solver_name,
            "regularisation": REGULARISATION,
            "position_gain": self.position.gain if self.position is not None else None,
            "acceleration": (
                self.acceleration.acceleration.tolist() if self.acceleration is not None else None
            ),
            "active_steps": int(np.count_nonzero(f & (SOLVED | VELOCITY | POSITION))),
            # 0 on the kinematic arm; a dynamic plant's lag can carry a joint past (rad or m)
            "position_crossing": float(self.crossing[i]),
            "infeasible_steps": int(np.count_nonzero(f & RELAXED)),
            "obstacles": [],
            "pairs": [],
        }
        if self.obstacles is not None:
            # the steps run (a live run has rows for every cycle it might have had)
            d = self.distances[: max(len(flags), 1), i]
            out["pairs"] = self.obstacles.labels()
            for j, obs in enumerate(self.obstacles.obstacles):
                cols = [n for n, (o, _, _) in enumerate(self.obstacles.pairs) if o == j]
                low = float(d[:, cols].min()) if cols else math.inf
                out["obstacles"].append({**obs.describe(), "min_distance": low})
                if obs.kind == "self":
                    out["collisions"] = self._self_report(i, j, cols, d)
        return out

    def _self_report(self, i: int, j: int, cols: list[int], d: NDArray[Any]) -> dict[str, Any]:
        """``meta["constraints"]["collisions"]`` of run ``i``: the self-collision pairs'
        count, the steps where one of their rows was active, the smallest distance and the
        pair where it was (``cols``: the pairs' columns of ``d``, obstacle ``j``)."""
        assert self.obstacles is not None
        rows = [r for r, n in enumerate(self.obstacles.avoided.tolist()) if n in set(cols)]
        active = self.obstacle_rows[:-1, i][:, rows].any(axis=1) if rows else np.zeros(0)
        if not cols:
            return {"pairs": 0, "active_steps": 0, "min_distance": None, "closest_pair": None}
        sub = d[:, cols]
        k, c = np.unravel_index(int(np.argmin(sub)), sub.shape)
        return {
            "pairs": len(cols),
            "active_steps": int(np.count_nonzero(active)),
            "min_distance": float(sub[k, c]),
            "closest_pair": self.obstacles.pairs[cols[int(c)]][1],
            "closest_step": int(k),
        }
