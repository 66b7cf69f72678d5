r"""The rows ``A qdot <= c`` of what the arm may not do, one class per kind of limit.

Each class returns its rows for a state, as pink's and mink's limits do. Joint limits are
boxes on ``qdot`` (``lower <= qdot <= upper``, i.e. the rows ``[I; -I] qdot <= [upper; -lower]``):
their ``bounds`` method (:meth:`PositionLimit.bounds`, ...) gives them in that form, which the
solver takes as simple bounds, and ``rows`` in the general one. With ``tau`` the control step:

- :class:`PositionLimit`, ``qdot_i <= gamma (q_max,i - q_i) / tau`` and
  ``-qdot_i <= gamma (q_i - q_min,i) / tau``, ``gamma`` in (0, 1]: the next sample
  ``q_i + tau qdot_i`` of the kinematic arm stays in ``[q_min,i, q_max,i]``;
- :class:`VelocityLimit`, ``|qdot_i| <= qdot_max,i``;
- :class:`AccelerationLimit`, ``|qdot_i - qdot_prev,i| <= a_max,i tau`` (``qdot_prev`` the
  command of the step before);
- :class:`ObstacleRows`, per (obstacle, arm sphere) pair the vector-field inequality

  .. math::

      -J_d \dot q \le \eta (d - d_{margin}), \qquad J_d = \nabla d(p)^T J_p(q),

  ``d`` the signed distance of :mod:`dqlqr.constraints.obstacles`, ``J_p`` Pinocchio's
  translational Jacobian of the sphere's frame origin in the world frame
  (``LOCAL_WORLD_ALIGNED``), ``eta`` the obstacle's gain (Marinho, Adorno et al., IEEE T-RO
  2019). It bounds the approach speed, ``d' >= -eta (d - margin)``: the distance decays at
  most exponentially towards the margin and does not cross it in continuous time.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.constraints.collision import GeometryRows, chain_reach
from dqlqr.constraints.obstacles import Geometric, Obstacle, Plane, Sphere
from dqlqr.errors import InputError

Array = NDArray[np.float64]


class Rows(NamedTuple):
    """``A qdot <= c``: ``A (r, nv)``, ``c (r,)``."""

    A: Array
    c: Array


def box_rows(lower: Array, upper: Array) -> Rows:
    """The finite sides of ``lower <= qdot <= upper`` as rows ``A qdot <= c``."""
    nv = lower.shape[0]
    eye = np.eye(nv)
    hi, lo = np.isfinite(upper), np.isfinite(lower)
    return Rows(np.vstack((eye[hi], -eye[lo])), np.concatenate((upper[hi], -lower[lo])))


class PositionLimit:
    """Joint position limits as velocity bounds (module docstring), ``gain`` = gamma.

    Parameters
    ----------
    lower, upper
        ``(nq,)`` position limits.
    joints
        ``(idx_q, idx_v)`` pairs of the joints with one coordinate and a finite limit.
    nv
        The robot's velocity dimension.
    gain
        gamma in (0, 1].
    """

    def __init__(
        self,
        lower: ArrayLike,
        upper: ArrayLike,
        joints: list[tuple[int, int]],
        nv: int,
        gain: float = 1.0,
    ) -> None:
        if not (np.isfinite(gain) and 0.0 < gain <= 1.0):
            raise InputError.about("position_gain", f"expected a number in (0, 1], got {gain!r}")
        self.gain = float(gain)
        self.idx_q = np.array([i for i, _ in joints], dtype=np.intp)
        self.idx_v = np.array([j for _, j in joints], dtype=np.intp)
        self.lower = np.asarray(lower, dtype=np.float64)[self.idx_q]
        self.upper = np.asarray(upper, dtype=np.float64)[self.idx_q]
        self.nv = nv
        self._joints = list(
            zip(
                self.idx_q.tolist(),
                self.idx_v.tolist(),
                self.lower.tolist(),
                self.upper.tolist(),
                strict=True,
            )
        )

    def bounds(self, q: Array, step: float) -> tuple[Array, Array]:
        """``(lower, upper)`` bounds ``(nv,)`` on ``qdot`` (infinite on unlimited joints)."""
        lo = np.full(self.nv, -np.inf)
        hi = np.full(self.nv, np.inf)
        x = q[self.idx_q]
        g = self.gain / step
        lo[self.idx_v] = (self.lower - x) * g
        hi[self.idx_v] = (self.upper - x) * g
        return lo, hi

    def rows(self, q: Array, step: float) -> Rows:
        """The rows ``A qdot <= c`` of :meth:`bounds`."""
        return box_rows(*self.bounds(q, step))

    def land(self, q: list[float], qdot: list[float], step: float) -> list[float]:
        """``qdot`` (floats, changed in place and returned) with each joint that the step
        ``q + step qdot`` (as :func:`pinocchio.integrate` computes it for these joints) would
        carry past a limit by rounding moved back onto it."""
        for iq, iv, lo, hi in self._joints:
            x, v = q[iq], qdot[iv]
            nxt = x + v * step
            if lo <= nxt <= hi:
                continue
            w = (min(max(nxt, lo), hi) - x) / step
            while w != 0.0 and not lo <= x + w * step <= hi:
                w = math.nextafter(w, 0.0)
            qdot[iv] = w
        return qdot


class VelocityLimit:
    """``|qdot_i| <= qdot_max,i`` (infinite: no limit on that joint)."""

    def __init__(self, velocity: ArrayLike) -> None:
        self.upper = np.asarray(velocity, dtype=np.float64)
        self.lower = -self.upper

    def bounds(self) -> tuple[Array, Array]:
        """``(lower, upper)`` bounds ``(nv,)`` on ``qdot``."""
        return self.lower, self.upper

    def rows(self) -> Rows:
        """The rows ``A qdot <= c`` of :meth:`bounds`."""
        return box_rows(self.lower, self.upper)


class AccelerationLimit:
    """``|qdot_i - qdot_prev,i| <= a_max,i tau``, ``a_max`` in rad/s^2 (or m/s^2)."""

    def __init__(self, acceleration: ArrayLike, nv: int) -> None:
        a = np.asarray(acceleration, dtype=np.float64)
        if a.shape != (nv,) or np.any(np.isnan(a)) or np.any(a <= 0):
            raise InputError.about(
                "acceleration", f"expected {nv} numbers > 0 (rad/s^2), got {a.tolist()!r}"
            )
        self.acceleration = a

    def bounds(self, qdot_prev: Array, step: float) -> tuple[Array, Array]:
        """``(lower, upper)`` bounds ``(nv,)`` on ``qdot``."""
        da = self.acceleration * step
        return qdot_prev - da, qdot_prev + da

    def rows(self, qdot_prev: Array, step: float) -> Rows:
        """The rows ``A qdot <= c`` of :meth:`bounds`."""
        return box_rows(*self.bounds(qdot_prev, step))


class ObstacleRows:
    """The arm spheres' distances to every obstacle, and the vector-field rows of the avoided
    ones (module docstring), from Pinocchio on a data of its own.

    Attributes
    ----------
    pairs
        ``(obstacle index, frame, radius)`` per (obstacle, arm sphere) pair, all obstacles.
    avoided
        The indices into :attr:`pairs` of the pairs of avoided obstacles: the rows' order.
    reach
        ``(avoided pairs, nv)``: per joint, a bound on the speed of the pair's point per unit
        joint speed (the length of the chain from the joint to the point; infinite past a joint
        that is not revolute), so that ``|J_d qdot| <= reach |qdot|`` without a Jacobian
        (:meth:`surely_hold` uses its largest entry).
    checks
        Per avoided pair, ``(pair index, eta, margin, largest reach)``: what
        :meth:`surely_hold` tests.
    """

    def __init__(self, robot: Any, obstacles: tuple[Obstacle, ...] | list[Obstacle]) -> None:
        import pinocchio as pin

        self._pin = pin
        self.obstacles = tuple(obstacles)
        self.model = robot.model
        self.data = self.model.createData()
        self.pairs: list[tuple[int, str, float]] = []
        frames: list[str] = []
        # the shapes and the arm's own links: coal's pairs (dqlqr.constraints.collision),
        # after the planes' and spheres' pairs
        geometric = [i for i, o in enumerate(self.obstacles) if isinstance(o, Geometric)]
        self.geometry = GeometryRows(robot, self.obstacles, geometric) if geometric else None
        for i, obs in enumerate(self.obstacles):
            if i in geometric:
                continue
            fr = obs.frames or (robot.frame,)
            radii = obs.radii or (0.0,) * len(fr)
            for f, r in zip(fr, radii, strict=True):
                if not self.model.existFrame(f):
                    raise InputError.about("frames", f"robot {robot.name!r} has no frame {f!r}")
                self.pairs.append((i, f, float(r)))
                if f not in frames:
                    frames.append(f)
        self.frame_ids = [int(self.model.getFrameId(f)) for f in frames]
        self._frame_of_pair = [frames.index(f) for _, f, _ in self.pairs]
        self.avoided = np.array(
            [j for j, (i, _, _) in enumerate(self.pairs) if self.obstacles[i].avoid],
            dtype=np.intp,
        )
        self._local = pin.LOCAL_WORLD_ALIGNED
        # per pair, the distance as floats: ("plane", normal, offset) or ("sphere", center,
        # radius); another kind falls back to its surface_distance
        self._shapes: list[tuple[str, list[float], float]] = []
        for i, _, r in self.pairs:
            obs = self.obstacles[i]
            if isinstance(obs, Plane):
                n = obs.normal.tolist()
                self._shapes.append(("plane", n, float(obs.normal @ obs.point) + r))
            elif isinstance(obs, Sphere):
                self._shapes.append(("sphere", obs.center.tolist(), obs.radius + r))
            else:
                self._shapes.append(("other", [], r))
        self._pair_shapes = list(zip(self._shapes, self._frame_of_pair, strict=True))
        avoid = [self.obstacles[self.pairs[j][0]] for j in self.avoided]
        self.reach = np.array(
            [self._reach(self.frame_ids[self._frame_of_pair[j]]) for j in self.avoided]
        ).reshape(-1, self.model.nv)
        self.checks = [
            (int(j), o.gain, o.margin, float(self.reach[r].max()))
            for r, (j, o) in enumerate(zip(self.avoided, avoid, strict=True))
        ]
        # the rows' -grad d per avoided pair (:meth:`rows_into`): a plane's is constant, the
        # others' (``_curved``) are made at each call; the frame of each row
        self._neg_grad = np.zeros((len(self.checks), 3))
        self._curved: list[tuple[int, int]] = []
        for r, (j, _, _, _) in enumerate(self.checks):
            kind, v, _ = self._shapes[j]
            if kind == "plane":
                self._neg_grad[r] = np.negative(v)
            else:
                self._curved.append((r, j))
        self._row_frame = [self._frame_of_pair[j] for j, _, _, _ in self.checks]
        self._n0 = len(self.pairs)  # the planes' and spheres' pairs
        self._r0 = len(self.checks)  # and their rows
        if self.geometry is not None:
            g = self.geometry
            self.pairs += g.pairs
            self.avoided = np.concatenate((self.avoided, g.avoided + self._n0))

    def _reach(self, frame_id: int) -> list[float]:
        """Per velocity index, the bound of :attr:`reach` for the origin of ``frame_id``
        (:func:`~dqlqr.constraints.collision.chain_reach`)."""
        frame = self.model.frames[frame_id]
        tail = float(np.linalg.norm(frame.placement.translation))
        return chain_reach(self.model, int(frame.parentJoint), tail)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    @property
    def n_rows(self) -> int:
        """The rows of the avoided pairs: one per plane's or sphere's pair, two per coal pair
        (:meth:`~dqlqr.constraints.collision.GeometryRows.rows_into`)."""
        return self._r0 + (self.geometry.n_rows if self.geometry is not None else 0)

    def labels(self) -> list[dict[str, Any]]:
        """JSON-able, per pair: the obstacle's name, the frame, the radius."""
        return [
            {"obstacle": self.obstacles[i].name, "frame": f, "radius": r} for i, f, r in self.pairs
        ]

    def _distances(self, points: list[list[float]]) -> list[float]:
        """The signed distance of every pair, its frame's origin at ``points[frame]`` (floats;
        one pass over the pairs)."""
        out = []
        for j, ((kind, v, off), n) in enumerate(self._pair_shapes):
            p = points[n]
            if kind == "plane":
                out.append(v[0] * p[0] + v[1] * p[1] + v[2] * p[2] - off)
            elif kind == "sphere":
                dx, dy, dz = p[0] - v[0], p[1] - v[1], p[2] - v[2]
                out.append(math.sqrt(dx * dx + dy * dy + dz * dz) - off)
            else:
                i, _, r = self.pairs[j]
                out.append(float(self.obstacles[i].surface_distance(np.array(p))) - r)
        return out

    def _gradient(self, j: int, p: list[float]) -> list[float]:
        """The unit gradient of pair ``j``'s distance at ``p`` (floats)."""
        kind, v, _ = self._shapes[j]
        if kind == "plane":
            return v
        if kind == "sphere":
            dx, dy, dz = p[0] - v[0], p[1] - v[1], p[2] - v[2]
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            return [dx / n, dy / n, dz / n] if n > 1e-12 else [0.0, 0.0, 1.0]
        i = self.pairs[j][0]
        return list(self.obstacles[i].gradient(np.array(p)))

    def distances(self, q: Array, exact: bool = False, run: int | None = None) -> list[float]:
        """The signed distance of every pair at ``q`` (Pinocchio's forward kinematics, then
        floats: a few pairs cost less as Python floats than as numpy calls). coal's pairs
        beyond their ``detection`` give the broad phase's lower bound unless ``exact``; ``run``:
        the closed loop's run, whose last evaluation the broad phase bounds these from
        (:meth:`~dqlqr.constraints.collision.GeometryRows.distances`)."""
        out: list[float] = []
        if self._n0:
            pin, model, data = self._pin, self.model, self.data
            pin.forwardKinematics(model, data, q)
            points = [
                pin.updateFramePlacement(model, data, f).translation.tolist()
                for f in self.frame_ids
            ]
            out = self._distances(points)
        if self.geometry is not None:
            out += self.geometry.distances(q, exact, run)
        return out

    def bounds(self, d: list[float]) -> list[tuple[float, float, float]]:
        """Per avoided row, ``(R / eta, R, d_j - margin)`` at the distances ``d`` of a
        configuration ``q_e`` (``R`` the pair's largest :attr:`reach`): what :meth:`hold_by`
        tests, made once for a reference the constraint stage keeps; coal's rows give one
        triple per gain (:meth:`~dqlqr.constraints.collision.GeometryRows.bounds`)."""
        out = [(top / gain, top, d[j] - margin) for j, gain, margin, top in self.checks]
        if self.geometry is not None:
            out += self.geometry.bounds(d[self._n0 :])
        return out

    @staticmethod
    def hold_by(bounds: list[tuple[float, float, float]], speed: float, moved: float) -> bool:
        """Whether every row of ``bounds`` (:meth:`bounds`) surely holds: ``speed = sum
        |qdot_i|``, ``moved = sum |q_i - q_e,i|`` (the joints' way since ``q_e``). With ``|J_d
        qdot| <= R speed`` and ``d(q) >= d(q_e) - R moved``, the row holds if ``R speed <= eta
        (d(q_e) - R moved - margin)``, i.e. ``R / eta speed + R moved <= d(q_e) - margin``."""
        for a, top, room in bounds:
            # "not <=": an infinite reach times 0 is NaN, which must not pass
            if not a * speed + top * moved <= room:
                return False
        return True

    def surely_hold(self, d: list[float], speed: float, moved: float = 0.0) -> bool:
        """Whether every avoided row holds by a bound alone (no Jacobian, no kinematics), at
        the distances ``d`` of ``q_e`` (:meth:`hold_by`)."""
        return self.hold_by(self.bounds(d), speed, moved)

    def _kinematics(self, q: Array) -> tuple[list[list[float]], list[Array]]:
        """Per frame, its origin (floats) and its translational Jacobian ``(3, nv)`` in the
        world frame (``LOCAL_WORLD_ALIGNED``) at ``q``: one Pinocchio pass for all frames (one
        call for a single frame, the common case)."""
        pin, model, data, local = self._pin, self.model, self.data, self._local
        if len(self.frame_ids) == 1:
            fid = self.frame_ids[0]
            # a frame Jacobian runs the forward kinematics of the joints that carry the frame
            J = pin.computeFrameJacobian(model, data, q, fid, local)
            return [pin.updateFramePlacement(model, data, fid).translation.tolist()], [J[:3]]
        pin.computeJointJacobians(model, data, q)
        points, jacobians = [], []
        for fid in self.frame_ids:
            # getFrameJacobian places data.oMf[fid] from the joint placements it uses
            jacobians.append(pin.getFrameJacobian(model, data, fid, local)[:3])
            points.append(data.oMf[fid].translation.tolist())
        return points, jacobians

    def rows_into(
        self, q: Array, A: Array, c: Array, run: tuple[int, int] | None = None
    ) -> list[float]:
        """The exact rows of the avoided pairs at ``q`` written into ``A (r, nv)`` and ``c
        (r,)`` (the constraint stage's buffers: nothing allocated but the distances); returns
        the signed distances of every pair (as :meth:`distances`). ``run``: ``(run, step)``
        of the closed loop, for coal's pairs' rows at the step before's witness points."""
        if self.geometry is None:
            return self._rows_into(q, A, c)
        r0 = self._r0
        d = self._rows_into(q, A[:r0], c[:r0]) if self._n0 else []
        return d + self.geometry.rows_into(q, A[r0:], c[r0:], run)

    def _rows_into(self, q: Array, A: Array, c: Array) -> list[float]:
        """:meth:`rows_into` for the planes and spheres."""
        points, jacobians = self._kinematics(q)
        fp = self._frame_of_pair
        d = self._distances(points)
        G = self._neg_grad  # -grad' J_p = -J_d: the row
        for r, j in self._curved:
            g = self._gradient(j, points[fp[j]])
            G[r] = (-g[0], -g[1], -g[2])
        if len(jacobians) == 1:
            np.dot(G, jacobians[0], out=A)
        else:
            for r, n in enumerate(self._row_frame):
                np.dot(G[r], jacobians[n], out=A[r])
        for r, (j, gain, margin, _) in enumerate(self.checks):
            c[r] = gain * (d[j] - margin)
        return d

    def evaluate(self, q: Array) -> tuple[list[float], Rows | None]:
        """``(d, rows)`` at ``q``: the signed distances of every pair, and the exact rows of the
        avoided pairs (None if no obstacle is avoided), with Pinocchio's translational
        Jacobians in the world frame (:meth:`rows_into`, into new arrays)."""
        r = self.n_rows
        A, c = np.empty((r, self.model.nv)), np.empty(r)
        d = self.rows_into(q, A, c)
        return d, (Rows(A, c) if r else None)
