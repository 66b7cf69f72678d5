r"""The reference at any time of a live run, sampled ahead once: ``h_d(t)``, ``dh_d/dt(t)``.

A live loop asks for the reference at the arm's time, every period; a trajectory's
``sample`` of one time costs far more than a period's budget (the paper's: about 0.2 ms, a
spline reference's more). :class:`ReferenceTable` samples it once, before the loop, on a
uniform grid, and interpolates between the knots by cubic Hermite pieces
(:mod:`dqlqr.hermite`) through ``h_d`` with the exact slopes ``dh_d``; ``dh_d/dt`` is the
pieces' derivative. Measured on the paper's reference at 1 ms knots (2000 random times):
``h_d`` within 9.4e-13 and ``dh_d`` within 1.2e-9 of the exact ones (relative to their largest
entries).

The same pieces carry ``H8-(h_d) C8`` (the matrix of the error and of ``N``,
:func:`dqlqr.dualquat.hminus_c8`): it is linear in ``h_d``, so its pieces through
``H8-(h_d) C8`` with the slopes ``H8-(dh_d) C8`` are ``H8-(.) C8`` of ``h_d``'s pieces, and one
product of a cycle gives the three (:meth:`ReferenceTable.for_step`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dqlqr.dualquat import HMC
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
        h_d, dh_d = sign * h_d, sign * dh_d
        # columns: h_d (8), then H8-(h_d) C8 (64, row-major)
        values = np.concatenate((h_d, h_d @ HMC), axis=1)
        self._spline = Hermite(0.0, step, values, np.concatenate((dh_d, dh_d @ HMC), axis=1))

    def one(self, t: float) -> tuple[Array, Array]:
        """``h_d(t)`` and ``dh_d/dt(t)`` (8,) each."""
        y, dy = self._spline.one(t)
        return y[:8], dy[:8]

    def for_step(self, t: float) -> tuple[Array, Array, Array]:
        """``h_d(t)``, ``dh_d/dt(t)`` (8,) and ``H8-(h_d(t)) C8`` (8, 8): a cycle's reference, by
        one product."""
        y, dy = self._spline.one(t)
        return y[:8], dy[:8], y[8:].reshape(8, 8)
