r"""What the closed loop drives: the arm, batched over the ``m`` runs of one loop.

The loop (:func:`dqlqr.simulate.simulate_many`) talks to a plant through three calls per
control step ``k`` (all arrays batched over the runs, first axis ``m``):

1. ``plant.measured()`` -> ``Q (m, nq)``: the joint positions the controller sees at ``t_k``;
2. the loop computes the joint-velocity command ``Qdot (m, nv)`` from them;
3. ``plant.apply(Qdot, step)``: the arm follows the command over ``[t_k, t_{k+1})``.

:class:`KinematicPlant` is the paper's simulation: the joints follow their velocity command
exactly, ``q_{k+1} = integrate(q_k, qdot_k step)`` (forward Euler for arms with ``nq == nv``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class Plant(ABC):
    """The arm the closed loop drives, for ``m`` runs at once (module docstring)."""

    kind: str = "plant"

    @abstractmethod
    def start(self, robot: Any, q0: Array, step: float, n_steps: int) -> None:
        """Reset to the start configurations ``q0 (m, nq)`` for a run of ``n_steps`` steps."""

    @abstractmethod
    def measured(self) -> Array:
        """The joint positions ``(m, nq)`` the controller sees now."""

    @abstractmethod
    def apply(self, qdot: Array, step: float) -> None:
        """Follow the joint-velocity command ``qdot (m, nv)`` for one control step."""

    def describe(self) -> dict[str, Any]:
        """JSON-able description for metadata."""
        return {"kind": self.kind}


class KinematicPlant(Plant):
    """The joints follow the command exactly: ``q_{k+1} = integrate(q_k, qdot_k step)``."""

    kind = "kinematic"

    def start(self, robot: Any, q0: Array, step: float, n_steps: int) -> None:
        self.robot = robot
        self.q = np.array(q0, dtype=np.float64)

    def measured(self) -> Array:
        return self.q

    def apply(self, qdot: Array, step: float) -> None:
        self.q = self.robot.advance_many(self.q, qdot * step)
