r"""Cubic Hermite interpolation on a uniform grid: values and slopes at knots, any time between.

On ``[t_k, t_{k+1}]``, ``s = (t - t_k) / tau``, the piece through the values ``y_k, y_{k+1}``
with the slopes ``d_k, d_{k+1}``:

.. math::

    y(t) = h_{00}(s) y_k + h_{10}(s)\,\tau d_k + h_{01}(s) y_{k+1} + h_{11}(s)\,\tau d_{k+1},

``h00 = 2s^3 - 3s^2 + 1``, ``h10 = s^3 - 2s^2 + s``, ``h01 = 3s^2 - 2s^3``, ``h11 = s^3 - s^2``:
``C^1``, the knot values exactly at the knots, fourth order between them when the slopes are
exact. Used for a schedule between its knots (:mod:`dqlqr.planner.spline`, slopes from
Eq. (13)) and for a reference sampled ahead for the live loop (slopes ``dh_d``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]


class Hermite:
    """The piecewise cubic of the module docstring through ``values (n, d)`` with ``slopes
    (n, d)`` at ``t_k = start + k tau``.

    Stored as per-interval power coefficients ``(n - 1, 4, d)`` of ``1, s, s^2, s^3``, so that
    one time costs one small product (:meth:`one`, :meth:`value`: a real-time loop's calls, the
    basis filled in place).
    """

    def __init__(self, start: float, tau: float, values: ArrayLike, slopes: ArrayLike) -> None:
        y = np.asarray(values, dtype=np.float64)
        d = np.asarray(slopes, dtype=np.float64) * tau
        if y.ndim != 2 or y.shape != d.shape or y.shape[0] < 2:
            raise InputError.about(
                "values", f"expected (n >= 2, d) values and slopes, got {y.shape}, {d.shape}"
            )
        self.start, self.tau = float(start), float(tau)
        self.end = self.start + (y.shape[0] - 1) * self.tau
        dy = y[1:] - y[:-1]
        c = np.empty((y.shape[0] - 1, 4, y.shape[1]))
        c[:, 0] = y[:-1]
        c[:, 1] = d[:-1]
        c[:, 2] = 3.0 * dy - 2.0 * d[:-1] - d[1:]
        c[:, 3] = d[:-1] + d[1:] - 2.0 * dy
        self._c = c
        self._last = c.shape[0] - 1
        self._slack = 1e-9 * max(1.0, abs(self.end))
        self._lo, self._hi = self.start - self._slack, self.end + self._slack
        self._inv = 1.0 / self.tau
        # the bases of one time, filled in place by one() and value(): (1, s, s^2, s^3) and its
        # derivative in t, (0, 1, 2 s, 3 s^2) / tau (the constant entries set once, here)
        self._basis = np.zeros((2, 4))
        self._basis[0, 0] = 1.0
        self._basis[1, 1] = self._inv
        self._basis1 = np.zeros(4)
        self._basis1[0] = 1.0

    def _check(self, lo: float, hi: float) -> None:
        if lo < self.start - self._slack or hi > self.end + self._slack:
            raise InputError.about(
                "t",
                f"asked for [{lo:g}, {hi:g}] s, the interpolant covers "
                f"[{self.start:g}, {self.end:g}] s",
            )

    def _piece(self, t: float) -> tuple[int, float]:
        """The piece holding ``t`` and ``s`` in it (a time outside the interpolant raises)."""
        if not self._lo <= t <= self._hi:
            self._check(t, t)
        x = (t - self.start) / self.tau  # as at(): the same piece
        i = int(x)  # t >= start - slack: x > -1, so int(x) >= 0
        if i > self._last:
            i = self._last
        return i, x - i

    def one(self, t: float) -> tuple[Array, Array]:
        """``y(t)`` and ``dy/dt(t)``, ``(d,)`` each, at one time (a real-time loop's call): one
        product of the two bases with the piece's coefficients."""
        i, s = self._piece(t)
        b = self._basis
        s2 = s * s
        b[0, 1] = s
        b[0, 2] = s2
        b[0, 3] = s2 * s
        b[1, 2] = 2.0 * s * self._inv
        b[1, 3] = 3.0 * s2 * self._inv
        out = b.dot(self._c[i])
        return out[0], out[1]

    def value(self, t: float) -> Array:
        """``y(t)`` (d,) at one time: :meth:`one` without the derivative."""
        i, s = self._piece(t)
        b = self._basis1
        s2 = s * s
        b[1] = s
        b[2] = s2
        b[3] = s2 * s
        out: Array = b.dot(self._c[i])
        return out

    def at(self, t: ArrayLike) -> Array:
        """``y(t)`` at the times ``t`` (c,): ``(c, d)``."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if tt.size:
            self._check(float(tt.min()), float(tt.max()))
        x = (tt - self.start) / self.tau
        i = np.clip(x.astype(np.intp), 0, self._last)
        s = (x - i)[:, None]
        c = self._c[i]
        out: Array = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * c[:, 3]))
        return out
