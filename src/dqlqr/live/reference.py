r"""The reference at any time of a live run, sampled ahead once: ``h_d(t)``, ``dh_d/dt(t)``.

A live loop asks for the reference at the arm's time, every period; a trajectory's
``sample`` of one time costs far more than a period's budget (the paper's: about 0.2 ms, a
spline reference's more). :class:`ReferenceTable` samples it once, before the loop, on a
uniform grid, and interpolates between the knots by cubic Hermite pieces
(:mod:`dqlqr.hermite`) through ``h_d`` with the exact slopes ``dh_d``; ``dh_d/dt`` is the
pieces' derivative: one product a cycle (:meth:`ReferenceTable.one`), and 256 bytes of
coefficients a knot (0.92 GB for an hour at 1 ms knots). Measured on the paper's
reference at 1 ms knots (2000 random times): ``h_d`` within 9.4e-13 and ``dh_d`` within 1.2e-9
of the exact ones (relative to their largest entries).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dqlqr.hermite import Hermite
from dqlqr.trajectory import Trajectory

Array = NDArray[np.float64]


class ReferenceTable:
    """``trajectory`` on ``[0, duration]`` sampled every ``step`` s, Hermite between.

    ``sign`` multiplies the reference (the run's reference sign, :mod:`dqlqr.sign`).
    """

    def __init__(
        self, trajectory: Trajectory, duration: float, step: float, sign: float = 1.0
    ) -> None:
        n = max(int(np.ceil(duration / step - 1e-9)), 1)
        t = np.arange(n + 1) * step
        h_d, dh_d = trajectory.sample(np.minimum(t, duration))
        self._spline = Hermite(0.0, step, sign * h_d, sign * dh_d)

    def one(self, t: float) -> tuple[Array, Array]:
        """``h_d(t)`` and ``dh_d/dt(t)`` (8,) each."""
        return self._spline.one(t)
