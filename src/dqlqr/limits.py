r"""Joint limits in the closed loop: the ``[limits]`` of a scenario, and their ``"scale"`` method.

With ``method = "qp"`` (the default) the limits are rows of the constrained step's QP
(:mod:`dqlqr.constraints`). With ``method = "scale"``, at every step, before the joints move
(:meth:`JointLimits.apply`):

1. **Velocity.** If any joint's commanded speed exceeds its limit, the whole command is scaled
   down by one factor,

   ``qdot <- qdot / s``,  ``s = max_i |qdot_i| / v_max,i``  (only when ``s > 1``),

   so every joint is within its limit and the direction of ``qdot`` (the task-space direction
   the controller asked for) is kept; only the speed along it is lost.
2. **Position.** A joint whose step ``q_i + step qdot_i`` would leave ``[lower_i, upper_i]`` has
   its velocity cut so that it lands exactly on the limit (``qdot_i = (upper_i - q_i) / step``
   or the lower one) and stays there while the command pushes outwards. Only that joint is
   cut: scaling the whole command instead would freeze the arm as long as one joint sits on a
   limit, while cutting one joint leaves the others free, and the closed loop then corrects
   the error with them on the next steps. The direction therefore changes when a position
   limit engages. Position limits apply to joints with one coordinate (revolute, prismatic);
   continuous joints (stored as ``(cos, sin)``) have none.

Cutting a speed never raises another, so the velocity limits still hold after step 2. The start
configuration must lie inside the position limits (:meth:`JointLimits.check_start`).

Limit values that are not finite, and velocity limits ``<= 0`` (some URDF writers put
``velocity="0"`` on joints without a limit), mean "no limit" for that joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]

#: Flag bit of a step whose velocity command was scaled down.
VELOCITY = 1
#: Flag bit of a step where at least one joint was stopped at a position limit (``"scale"``),
#: or a position row was active (``"qp"``).
POSITION = 2
#: Flag bits of the constraint stage (:mod:`dqlqr.constraints`): an acceleration row active,
#: an obstacle row active, the QP solved (the unconstrained ``qdot`` violated a row), rows
#: relaxed because they could not all hold.
ACCELERATION = 4
OBSTACLE = 8
SOLVED = 16
RELAXED = 32

#: How a ``[limits]`` table is enforced: the QP of :mod:`dqlqr.constraints` (the default), or
#: the scaling and stopping of :meth:`JointLimits.apply`.
METHODS: tuple[str, ...] = ("qp", "scale")


class JointLimits:
    """Joint position and velocity limits of one robot, enforced as the module docstring says.

    Build one with :meth:`from_robot` (the URDF's limits, optionally replaced or scaled).

    Parameters
    ----------
    lower, upper
        Position limits ``(nq,)`` (rad or m); ``None`` disables position limits.
    velocity
        Velocity limits ``(nv,)`` (rad/s or m/s); ``None`` disables velocity limits.
    scalar_joints
        ``(idx_q, idx_v)`` pairs of the joints with one coordinate: the ones position limits
        apply to.
    joint_names
        Names by velocity index, for messages.
    source
        Where the limits come from (``"urdf"``, ``"scenario"``), for :meth:`describe`.
    method
        ``"qp"`` (:mod:`dqlqr.constraints`) or ``"scale"`` (:meth:`apply`).
    solver
        The QP backend (:class:`dqlqr.constraints.solve.QPSolver`), for ``"qp"``.
    position_gain
        gamma in (0, 1] of the position rows ``qdot_i <= gamma (q_max,i - q_i) / step``.
    acceleration
        ``(nv,)`` acceleration limits (rad/s^2) of the QP's rows, or None.
    """

    def __init__(
        self,
        lower: ArrayLike | None,
        upper: ArrayLike | None,
        velocity: ArrayLike | None,
        scalar_joints: list[tuple[int, int]],
        joint_names: list[str] | None = None,
        source: str = "urdf",
        *,
        method: str = "qp",
        solver: str = "daqp",
        position_gain: float = 1.0,
        acceleration: ArrayLike | None = None,
    ) -> None:
        if method not in METHODS:
            raise InputError.about("method", f'expected "qp" or "scale", got {method!r}')
        if not (np.isfinite(position_gain) and 0.0 < position_gain <= 1.0):
            raise InputError.about(
                "position_gain", f"expected a number in (0, 1], got {position_gain!r}"
            )
        self.method, self.solver, self.position_gain = method, solver, float(position_gain)
        self.acceleration: Array | None = None
        if acceleration is not None:
            a = np.array(acceleration, dtype=np.float64)
            if a.ndim != 1 or np.any(np.isnan(a)) or np.any(a <= 0):
                raise InputError.about(
                    "acceleration", f"expected numbers > 0 (rad/s^2), got {a.tolist()!r}"
                )
            self.acceleration = a
        self.source = source
        self.joint_names = joint_names
        self.velocity: Array | None = None
        if velocity is not None:
            v = np.array(velocity, dtype=np.float64)
            if v.ndim != 1 or np.any(np.isnan(v)):
                raise InputError(f"velocity limits: expected numbers (rad/s), got {velocity!r}")
            self.velocity = np.where(np.isfinite(v) & (v > 0), v, np.inf)
        self.lower: Array | None = None
        self.upper: Array | None = None
        self._idx_q = np.array([i for i, _ in scalar_joints], dtype=np.intp)
        self._idx_v = np.array([j for _, j in scalar_joints], dtype=np.intp)
        if (lower is None) != (upper is None):
            raise InputError("position limits: give both lower and upper, or neither")
        if lower is not None and upper is not None:
            lo = np.array(lower, dtype=np.float64)
            hi = np.array(upper, dtype=np.float64)
            if lo.shape != hi.shape or lo.ndim != 1 or np.any(np.isnan(lo) | np.isnan(hi)):
                raise InputError(
                    f"position limits: expected lower and upper of one length, got "
                    f"{lo.shape} and {hi.shape}"
                )
            bad = np.flatnonzero(lo[self._idx_q] > hi[self._idx_q])
            if bad.size:
                i = int(self._idx_q[bad[0]])
                raise InputError(
                    f"position limits: lower {lo[i]:g} > upper {hi[i]:g} for "
                    f"{self._name(int(self._idx_v[bad[0]]))}"
                )
            self.lower, self.upper = lo, hi
            finite = np.isfinite(lo[self._idx_q]) | np.isfinite(hi[self._idx_q])
            self._idx_q, self._idx_v = self._idx_q[finite], self._idx_v[finite]

    @classmethod
    def from_robot(
        cls,
        robot: Any,
        *,
        velocity: bool | ArrayLike = True,
        position: bool = True,
        velocity_scale: float = 1.0,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        method: str = "qp",
        solver: str = "daqp",
        position_gain: float = 1.0,
        acceleration: ArrayLike | None = None,
    ) -> JointLimits:
        """The limits of ``robot`` (a :class:`dqlqr.robot.Robot`), from its URDF by default.

        Parameters
        ----------
        velocity
            ``True``: the URDF's velocity limits; ``False``: none; or ``nv`` numbers (rad/s)
            that replace them.
        position
            Enforce position limits.
        velocity_scale
            A factor ``> 0`` on the velocity limits (``0.5``: half the rated speeds).
        lower, upper
            ``nq`` numbers that replace the URDF's position limits (each may be given alone).
        method, solver, position_gain, acceleration
            As the class's parameters (``acceleration``: ``nv`` numbers, rad/s^2).
        """
        if acceleration is not None and np.shape(acceleration) != (robot.nv,):
            raise InputError.about(
                "acceleration",
                f"expected {robot.nv} numbers (rad/s^2) for robot {robot.name!r}, got "
                f"shape {np.shape(acceleration)}",
            )
        how: dict[str, Any] = {
            "method": method,
            "solver": solver,
            "position_gain": position_gain,
            "acceleration": acceleration,
        }
        if not (np.isfinite(velocity_scale) and velocity_scale > 0):
            raise InputError.about(
                "velocity_scale", f"expected a number > 0, got {velocity_scale!r}"
            )
        source = "urdf"
        vel: Array | None
        if velocity is True:
            vel = robot.velocity_limits
        elif velocity is False:
            vel = None
        else:
            vel = np.asarray(velocity, dtype=np.float64)
            if vel.shape != (robot.nv,):
                raise InputError(
                    f"velocity limits: expected {robot.nv} numbers (rad/s) for robot "
                    f"{robot.name!r}, got shape {vel.shape}"
                )
            if np.any(np.isnan(vel)) or np.any(vel <= 0):
                raise InputError(
                    f"velocity limits: expected numbers > 0 (rad/s), got {vel.tolist()}"
                )
            source = "scenario"
        if vel is not None:
            vel = vel * velocity_scale
        scalar = [
            (int(j.idx_q), int(j.idx_v))
            for j in list(robot.model.joints)[1:]
            if j.nq == 1 and j.nv == 1
        ]
        lo, hi = robot.lower_limits, robot.upper_limits
        for name, given, into in (("lower", lower, lo), ("upper", upper, hi)):
            if given is not None:
                arr = np.asarray(given, dtype=np.float64)
                if arr.shape != (robot.nq,) or np.any(np.isnan(arr)):
                    raise InputError(
                        f"{name} position limits: expected {robot.nq} numbers for robot "
                        f"{robot.name!r}, got {np.asarray(given).tolist()!r}"
                    )
                into[:] = arr
                source = "scenario"
        names = _velocity_names(robot)
        if not position:
            return cls(None, None, vel, scalar, joint_names=names, source=source, **how)
        return cls(lo, hi, vel, scalar, joint_names=names, source=source, **how)

    @property
    def has_position(self) -> bool:
        """Whether some joint has a finite position limit."""
        return self.lower is not None and self._idx_q.size > 0

    @property
    def position_joints(self) -> list[tuple[int, int]]:
        """``(idx_q, idx_v)`` of the joints with a finite position limit."""
        if not self.has_position:
            return []
        return [(int(i), int(j)) for i, j in zip(self._idx_q, self._idx_v, strict=True)]

    def _name(self, iv: int) -> str:
        if self.joint_names is not None and iv < len(self.joint_names):
            return f"joint {self.joint_names[iv]!r}"
        return f"joint {iv}"

    def check_start(self, q: ArrayLike, name: str = "q0") -> None:
        """Raise :class:`InputError` if ``q`` lies outside the position limits."""
        if not self.has_position:
            return
        assert self.lower is not None and self.upper is not None
        qq = np.asarray(q, dtype=np.float64)
        lo, hi = self.lower[self._idx_q], self.upper[self._idx_q]
        x = qq[self._idx_q]
        bad = np.flatnonzero((x < lo) | (x > hi))
        if bad.size:
            i = int(bad[0])
            raise InputError.about(
                name,
                f"{self._name(int(self._idx_v[i]))} = {x[i]:g} is outside its position "
                f"limits [{lo[i]:g}, {hi[i]:g}]; start inside them, or run without limits",
            )

    def apply(self, q: Array, qdot: Array, step: float) -> tuple[Array, int]:
        """``(qdot_limited, flags)`` for one step from ``q`` (module docstring).

        ``flags`` is ``0``, or :data:`VELOCITY` and/or :data:`POSITION` or-ed together when the
        velocity was scaled or a joint was stopped at a position limit. The step ``q + step
        qdot_limited`` (as :func:`pinocchio.integrate` computes it for these joints) never
        leaves ``[lower, upper]``.
        """
        flags = 0
        out = qdot
        if self.velocity is not None:
            ratio = float(np.max(np.abs(qdot) / self.velocity))
            if ratio > 1.0:
                out = qdot / ratio
                flags |= VELOCITY
        if self.has_position:
            assert self.lower is not None and self.upper is not None
            iq, iv = self._idx_q, self._idx_v
            x = q[iq]
            nxt = x + out[iv] * step
            lo, hi = self.lower[iq], self.upper[iq]
            over = (nxt > hi) | (nxt < lo)
            if over.any():
                out = np.array(out, dtype=np.float64)  # never modify the caller's array
                for k in np.flatnonzero(over):
                    bound = hi[k] if nxt[k] > hi[k] else lo[k]
                    v = (bound - x[k]) / step
                    # the same float operations as integrate: land on the bound, never past it
                    while v != 0.0 and not lo[k] <= x[k] + v * step <= hi[k]:
                        v = np.nextafter(v, 0.0)
                    out[iv[k]] = v
                flags |= POSITION
        return out, flags

    def describe(self) -> dict[str, Any]:
        """JSON-able: which limits are enforced, and the velocity limits used."""
        vel = None
        if self.velocity is not None:
            vel = [float(v) if np.isfinite(v) else None for v in self.velocity]
        return {
            "source": self.source,
            "velocity": vel,
            "position": self.has_position,
            "method": self.method,
            "solver": self.solver if self.method == "qp" else None,
            "position_gain": self.position_gain,
            "acceleration": None if self.acceleration is None else self.acceleration.tolist(),
        }


def _velocity_names(robot: Any) -> list[str]:
    """Joint names by velocity index (a joint with nv > 1 gives ``name[0]``, ``name[1]``...)."""
    names: list[str] = []
    for j, name in zip(list(robot.model.joints)[1:], list(robot.model.names)[1:], strict=True):
        names += [str(name)] if j.nv == 1 else [f"{name}[{i}]" for i in range(j.nv)]
    return names


def count_flags(flags: ArrayLike) -> dict[str, int]:
    """Steps each limit engaged on: ``velocity_limited_steps``, ``position_limited_steps``,
    ``acceleration_limited_steps``, ``obstacle_limited_steps``."""
    f = np.asarray(flags, dtype=np.int64)
    return {
        "velocity_limited_steps": int(np.count_nonzero(f & VELOCITY)),
        "position_limited_steps": int(np.count_nonzero(f & POSITION)),
        "acceleration_limited_steps": int(np.count_nonzero(f & ACCELERATION)),
        "obstacle_limited_steps": int(np.count_nonzero(f & OBSTACLE)),
    }
