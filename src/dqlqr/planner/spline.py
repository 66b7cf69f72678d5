r"""A schedule at any time: ``P(t)`` and ``xi(t)`` between the knots of its grid.

A schedule (:class:`dqlqr.planner.Schedule`) holds ``P_k``, ``xi_k`` at ``t_k = k tau``. A loop
on another clock (a 1 kHz arm playing a 10 ms plan, a jittery period, a receding-horizon
window) asks for them in between. Between two knots each is the cubic Hermite piece
(:mod:`dqlqr.hermite`) through the two knot values whose slopes are the right-hand side of
Eq. (13) evaluated there,

.. math::

    \dot P_k = -P_k A_k - A_k^T P_k + P_k R_k^{-1} P_k - Q_k, \qquad
    \dot \xi_k = -A_k^T \xi_k + P_k R_k^{-1} \xi_k - P_k c_k:

``C^1`` in time, exact at the knots, and fourth-order accurate between them when the knots are
(the slopes are the equation's own, not differences). Measured
(``tests/test_spline.py``, the paper's weights): an LSODA schedule at 10 ms, asked at the 1 ms
grid, is within 1.0e-4 (``P``) and 8.8e-5 (``xi``) of an LSODA solve at 1 ms, relative to their
largest entries (linear interpolation: 9.3e-3 and 9.2e-3); the largest error is near ``t_f``,
where ``P`` rises within ``sqrt(r / q) = 0.03 s``. Played at 1 ms, an RK4 schedule at 10 ms gives
an Err. 0.14% below the 1 ms schedule's (the paper's Euler at 10 ms: 1.3% above, the first-order
error of its knots, not of the interpolation).

``R^{-1}(t)`` is the inverse of ``R(t)`` at ``t`` itself (exact), the schedule's constant one
when ``R`` is.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.grid import chunks
from dqlqr.hermite import Hermite
from dqlqr.planner.dynamics import ModelledDisturbance, error_dynamics_on, riccati_rhs
from dqlqr.planner.schedule import IU0, IU1, PACK, Schedule
from dqlqr.trajectory import Trajectory
from dqlqr.weights import Weights

Array = NDArray[np.float64]


class ScheduleSpline:
    """``P(t)``, ``xi(t)`` and the law ``u = -R^{-1}(t) (P(t) e + xi(t))`` at any ``t`` of a
    schedule's horizon (module docstring).

    Parameters
    ----------
    schedule
        The schedule, planned for ``trajectory``, ``weights`` and ``disturbance`` (the slopes
        are Eq. (13)'s right-hand side with their ``A``, ``c``, ``Q``, ``R``).
    trajectory, weights, disturbance
        What it was planned for.
    offset
        The schedule's ``t = 0`` is the time ``offset`` (a receding-horizon window's start):
        :meth:`law_at` takes times on the loop's clock.

    The slopes are computed on first use (one batched right-hand side over the grid: about
    0.1 ms per 1000 knots), not when the object is made. With a constant ``R`` the law is
    interpolated as such (``R^{-1}`` times the knots and slopes): :meth:`law_at_one` is then one
    product of a basis of 4 with the piece's 4 x 44 coefficients (4 x 72 when ``R^{-1}`` is not a
    multiple of the identity).
    """

    def __init__(
        self,
        schedule: Schedule,
        trajectory: Trajectory,
        weights: Weights,
        disturbance: ModelledDisturbance | None = None,
        *,
        offset: float = 0.0,
    ) -> None:
        self.schedule = schedule
        self.trajectory, self.weights, self.disturbance = trajectory, weights, disturbance
        self.offset = float(offset)
        self._tau = schedule.step
        self._last = schedule.n_steps - 1
        self._end = schedule.horizon
        rinv = schedule.Rinv_constant
        self._rho: float | None = None
        if rinv is not None and np.array_equal(rinv, rinv[0, 0] * np.eye(8)):
            self._rho = float(rinv[0, 0])
        self._rinv = rinv
        self._y: tuple[Array, Array] | None = None
        self._spline: Hermite | None = None
        self._law_spline: Hermite | None = None
        self._gidx, self._nG = PACK, 36
        # the feed-forward LQR: planned with c = 0 (xi = 0 throughout), its law adds c(t)
        self._ff = weights.feedforward and weights.rate is None

    def _c_at(self, t: Array) -> Array:
        """``c(t)`` (c, 8) of Eq. (5) with the modelled disturbance at the loop times ``t``: the
        feed-forward LQR's ``f``."""
        h_d, dh_d = self.trajectory.sample(t)
        return error_dynamics_on(t, h_d, dh_d, self.disturbance)[1]

    def _knots(self) -> tuple[Array, Array]:
        """``Y = [P upper (36), xi (8)]`` at the knots and its slopes, Eq. (13)'s right-hand
        side (computed once)."""
        if self._y is not None:
            return self._y
        s = self.schedule
        y = np.concatenate((s.P_upper, s.xi), axis=1)
        dy = np.empty_like(y)
        for sl in chunks(s.t.size):
            t = s.t[sl] + self.offset
            h_d, dh_d = self.trajectory.sample(t)
            A, c = error_dynamics_on(t, h_d, dh_d, self.disturbance)
            if self._ff:
                c = np.zeros_like(c)
            P = s.P_upper[sl][:, PACK]
            dP, dxi = riccati_rhs(P, s.xi[sl], A, c, self.weights.q.at(t), s.Rinv[sl])
            dy[sl, :36] = dP[:, IU0, IU1]
            dy[sl, 36:] = dxi
        self._y = (y, dy)
        return self._y

    def _hermite(self) -> Hermite:
        """The interpolant of ``Y = [P upper (36), xi (8)]`` (:meth:`_knots`)."""
        if self._spline is None:
            self._spline = Hermite(self.offset, self._tau, *self._knots())
        return self._spline

    def _law(self) -> Hermite | None:
        r"""With a constant ``R``: the interpolant of the law ``[G = R^{-1} P, f = R^{-1} xi]``
        through ``R^{-1}`` times the knots and their slopes, which is ``R^{-1}`` times
        :meth:`_hermite` (the pieces are linear in the knots), so that the law at a time is one
        product (:meth:`law_at_one`); None when ``R`` varies. ``G``'s columns: its upper
        triangle (36, ``G`` is symmetric when ``R^{-1} = rho I``), else its 64 entries."""
        if self._law_spline is not None or self._rinv is None:
            return self._law_spline
        y, dy = self._knots()
        both = []
        for z in (y, dy):
            if self._rho is not None:
                both.append(z * self._rho)
            else:
                P, xi = z[:, :36][:, PACK], z[:, 36:]
                G = (self._rinv @ P).reshape(z.shape[0], 64)
                both.append(np.concatenate((G, xi @ self._rinv.T), axis=1))
        self._law_spline = Hermite(self.offset, self._tau, both[0], both[1])
        # G = y[gidx] (8, 8) of the values y: the upper triangle both ways, or all 64 in order
        self._gidx = PACK if self._rho is not None else np.arange(64).reshape(8, 8)
        self._nG = 36 if self._rho is not None else 64
        return self._law_spline

    def at(self, t: ArrayLike) -> tuple[Array, Array]:
        """``P(t) (c, 8, 8)`` and ``xi(t) (c, 8)`` at the loop times ``t`` (c,)."""
        y = self._hermite().at(t)
        return y[:, :36][:, PACK], np.ascontiguousarray(y[:, 36:])

    def law_at(self, t: ArrayLike) -> tuple[Array, Array]:
        """The gains ``G = R^{-1}(t) P(t) (c, 8, 8)`` and ``f = R^{-1}(t) xi(t) (c, 8)``, so that
        ``u = -(G e + f)`` (Eqs. (8), (10), (14)), at the loop times ``t`` (c,)."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        law = self._law()
        if law is not None:
            y = law.at(tt)
            G, f = y[:, self._gidx], np.ascontiguousarray(y[:, self._nG :])
        else:
            P, xi = self.at(tt)
            rinv = self._rinv_at(tt)
            G, f = rinv @ P, (rinv @ xi[..., None])[..., 0]
        if self._ff:  # the feed-forward LQR: -u = R^-1 P e + c
            f = f + self._c_at(tt)
        return G, f

    def law_at_one(self, t: float) -> tuple[Array, Array]:
        """:meth:`law_at` at one time, for a real-time loop: ``G (8, 8)``, ``f (8,)``; with a
        constant ``R``, one product of the basis with a piece's coefficients."""
        law = self._law_spline if self._law_spline is not None else self._law()
        if law is not None:
            y = law.value(t)
            G, f = y[self._gidx], y[self._nG :]
        else:
            y = self._hermite().value(t)
            rinv = self._rinv_at(np.array([t]))[0]
            G, f = rinv.dot(y[PACK]), rinv.dot(y[36:])
        if self._ff:  # the feed-forward LQR: -u = R^-1 P e + c
            f = f + self._c_at(np.array([t]))[0]
        return G, f

    def _rinv_at(self, t: Array) -> Array:
        if self._rinv is not None:
            return self._rinv
        R = self.weights.r.at(t)
        ri = np.linalg.inv(R)
        return np.asarray(0.5 * (ri + np.swapaxes(ri, -1, -2)), dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        """JSON-able: the interpolation, the knots' step and the offset."""
        return {
            "interpolation": "cubic Hermite, Eq. (13) slopes",
            "knot_step": self._tau,
            "offset": self.offset,
        }
