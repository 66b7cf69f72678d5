r"""The rows ``A qdot <= c`` of what the arm may not do, one class per kind of limit.

Each class returns its rows for a state, as pink's and mink's limits do. Joint limits are
boxes on ``qdot`` (``lower <= qdot <= upper``, i.e. the rows ``[I; -I] qdot <= [upper; -lower]``):
:meth:`bounds` gives them in that form, which the solver takes as simple bounds, and
:meth:`rows` in the general one. With ``tau`` the control step:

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

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.constraints.obstacles import Obstacle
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

    def land(self, q: Array, qdot: Array, step: float) -> Array:
        """``qdot`` with each joint that the step ``q + step qdot`` (as :func:`pinocchio.integrate`
        computes it for these joints) would carry past a limit by rounding moved back onto it."""
        x = q[self.idx_q]
        v = qdot[self.idx_v]
        nxt = x + v * step
        over = (nxt > self.upper) | (nxt < self.lower)
        if not over.any():
            return qdot
        out = np.array(qdot, dtype=np.float64)
        for k in np.flatnonzero(over):
            lo, hi = self.lower[k], self.upper[k]
            w = float(np.clip(x[k] + v[k] * step, lo, hi) - x[k]) / step
            while w != 0.0 and not lo <= x[k] + w * step <= hi:
                w = float(np.nextafter(w, 0.0))
            out[self.idx_v[k]] = w
        return out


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
    """

    def __init__(self, robot: Any, obstacles: tuple[Obstacle, ...] | list[Obstacle]) -> None:
        import pinocchio as pin

        self._pin = pin
        self.obstacles = tuple(obstacles)
        self.model = robot.model
        self.data = self.model.createData()
        self.pairs: list[tuple[int, str, float]] = []
        frames: list[str] = []
        for i, obs in enumerate(self.obstacles):
            fr = obs.frames or (robot.frame,)
            radii = obs.radii or (0.0,) * len(fr)
            for f, r in zip(fr, radii, strict=True):
                if not self.model.existFrame(f):
                    raise InputError.about("frames", f"robot {robot.name!r} has no frame {f!r}")
                self.pairs.append((i, f, float(r)))
                if f not in frames:
                    frames.append(f)
        self.frame_ids = [int(self.model.getFrameId(f)) for f in frames]
        self._frame_of_pair = np.array([frames.index(f) for _, f, _ in self.pairs], dtype=np.intp)
        self.avoided = np.array(
            [j for j, (i, _, _) in enumerate(self.pairs) if self.obstacles[i].avoid],
            dtype=np.intp,
        )
        self._radii = np.array([r for _, _, r in self.pairs])
        # per obstacle, its pairs (a slice of the pairs, in order)
        self._groups: list[tuple[Obstacle, slice]] = []
        start = 0
        for i, obs in enumerate(self.obstacles):
            n = sum(1 for j, _, _ in self.pairs if j == i)
            self._groups.append((obs, slice(start, start + n)))
            start += n
        avoid = [self.obstacles[i] for i, _, _ in (self.pairs[j] for j in self.avoided)]
        self._gain = np.array([o.gain for o in avoid])
        self._margin = np.array([o.margin for o in avoid])
        self._local = pin.LOCAL_WORLD_ALIGNED

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    def labels(self) -> list[dict[str, Any]]:
        """JSON-able, per pair: the obstacle's name, the frame, the radius."""
        return [
            {"obstacle": self.obstacles[i].name, "frame": f, "radius": r} for i, f, r in self.pairs
        ]

    def evaluate(self, q: Array) -> tuple[Array, Rows | None]:
        """``(d, rows)`` at ``q``: the signed distances ``(n_pairs,)`` of every pair, and the
        rows of the avoided pairs (None if no obstacle is avoided)."""
        pin, model, data = self._pin, self.model, self.data
        pin.computeJointJacobians(model, data, q)
        points = np.empty((len(self.frame_ids), 3))
        jacobians = np.empty((len(self.frame_ids), 3, model.nv))
        for n, fid in enumerate(self.frame_ids):
            # getFrameJacobian places data.oMf[fid] from the joint placements it uses
            jacobians[n] = pin.getFrameJacobian(model, data, fid, self._local)[:3]
            points[n] = data.oMf[fid].translation
        p = points[self._frame_of_pair]
        d = np.empty(len(self.pairs))
        grad = np.empty((len(self.pairs), 3))
        for obs, sl in self._groups:
            d[sl] = obs.surface_distance(p[sl])
            grad[sl] = obs.gradient(p[sl])
        d -= self._radii
        if self.avoided.size == 0:
            return d, None
        a = self.avoided
        Jd = np.einsum("pi,piv->pv", grad[a], jacobians[self._frame_of_pair[a]])
        return d, Rows(-Jd, self._gain * (d[a] - self._margin))
