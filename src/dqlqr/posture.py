r"""A posture task in the null space of the pose Jacobian, for redundant arms.

A 7-joint arm tracking a 6-DOF pose has one joint motion left that does not move the tool;
left alone, the joints drift along it. The posture term pulls them towards a home
configuration without disturbing the task:

    ``qdot <- qdot + (I - N^+ N) k_posture (q_home (-) q)``,

where ``q_home (-) q`` is :func:`pinocchio.difference` (``q_home - q`` for revolute joints, right
also for continuous ones) and ``I - N^+ N`` the projector onto the null space of
``N = H8-(h_d) C8 J``. ``H8-(h_d) C8`` is invertible, so that null space is the one of the pose
Jacobian ``J``; the projector is built from ``J``'s SVD, keeping singular values above
``rank_tolerance`` times the largest as the range. It is exact, not damped: near a
singularity the direction that is being lost counts as range, so the posture term never
pushes the tool.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]


class NullspacePosture:
    """``(I - N^+ N) k (q_home (-) q)``: pull the joints towards ``q_home`` in the null space.

    Parameters
    ----------
    q_home
        The preferred configuration ``(nq,)``.
    gain
        ``k_posture`` in 1/s, ``>= 0`` (``0`` turns the term off).
    rank_tolerance
        Relative singular value below which a direction of ``J`` counts as null.
    """

    def __init__(self, q_home: ArrayLike, gain: float = 1.0, rank_tolerance: float = 1e-6) -> None:
        q = np.array(q_home, dtype=np.float64)
        if q.ndim != 1 or not np.all(np.isfinite(q)):
            raise InputError(f"posture q_home: expected finite joint values, got {q_home!r}")
        if not (np.isfinite(gain) and gain >= 0):
            raise InputError(f"posture gain: expected a finite number >= 0 (1/s), got {gain!r}")
        self.q_home = q
        self.gain = float(gain)
        self.rank_tolerance = float(rank_tolerance)

    def velocity(self, robot: Any, q: Array, J: Array) -> Array:
        """The null-space joint velocity ``(nv,)`` at ``q`` with pose Jacobian ``J`` (8, nv)."""
        if self.q_home.shape != (robot.nq,):
            raise InputError(
                f"posture q_home: expected {robot.nq} joint values for robot {robot.name!r}, "
                f"got {self.q_home.shape[0]}"
            )
        if self.gain == 0.0:
            return np.zeros(robot.nv)
        pull = self.gain * robot.difference(q, self.q_home)
        _, s, Vt = np.linalg.svd(J, full_matrices=True)
        rank = int(np.count_nonzero(s > self.rank_tolerance * s[0])) if s.size else 0
        V_range = Vt[:rank]
        return np.asarray(pull - V_range.T @ (V_range @ pull), dtype=np.float64)

    def check_step(self, step: float) -> None:
        """Refuse a gain the sampled loop cannot follow at the control step ``step``.

        The joints follow each command for ``step`` s, so in the null space the distance to
        ``q_home`` obeys ``d_{k+1} = (1 - step k_posture) d_k``: a first-order loop as K's, stable
        only for ``step k_posture < 2`` (:data:`~dqlqr.planner.stiffness.CLOSED_LOOP_LIMIT`).

        Raises
        ------
        InputError
            With ``key = "gain"``, the bound and the largest gain this step allows.
        """
        from dqlqr.planner.stiffness import CLOSED_LOOP_LIMIT

        if step * self.gain < CLOSED_LOOP_LIMIT:
            return
        raise InputError.about(
            "gain",
            f"{self.gain:g} 1/s cannot be followed at the step {step:g} s: the null-space "
            f"distance to q_home is multiplied by 1 - step * gain = {1 - step * self.gain:.3g} "
            f"each step, which needs step * gain < {CLOSED_LOOP_LIMIT:g}; expected a gain below "
            f"{CLOSED_LOOP_LIMIT / step:.4g} 1/s (or a smaller step)",
            value=self.gain,
            expected=f"< {CLOSED_LOOP_LIMIT / step:.4g}",
        )

    def describe(self) -> dict[str, Any]:
        """JSON-able description."""
        return {"q_home": [float(x) for x in self.q_home], "gain": self.gain}
