"""An independent solve of the Riccati and feed-forward equations, Eq. (13) (test and benchmark
helper): scipy's ``solve_ivp`` LSODA on all 64 + 8 entries of ``P`` and ``xi``, written as a
user writes it, none of dqlqr's solver code. ``tests/test_lqr.py`` checks the planners against
it; ``benchmarks/bench_plan.py`` measures their accuracy with it.
"""

from __future__ import annotations

import itertools

import numpy as np

from dqlqr import dualquat as dq
from dqlqr.trajectory import PaperTrajectory, Trajectory
from dqlqr.weights import Weights


def full_solve(
    weights: Weights,
    horizon: float,
    step: float,
    rtol: float,
    atol: float,
    trajectory: Trajectory | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``P (N+1, 8, 8)`` and ``xi (N+1, 8)`` of Eq. (13) on ``t_k = k step``, backwards from
    ``P(t_f) = S``, ``xi(t_f) = 0``: the reference (default the paper's) and
    ``A = H8-(h_d* dh_d)``, ``c = -h_d* dh_d`` evaluated inside the right-hand side,

        ``dP/dt = -P A - A' P + P R^-1 P - Q(t)``,  ``dxi/dt = -A' xi + P R^-1 xi - P c``,

    restarted at the knots of ``Q`` (constant ``R``), at the tolerances ``rtol``, ``atol``."""
    from scipy.integrate import solve_ivp

    reference = PaperTrajectory() if trajectory is None else trajectory
    rinv = np.linalg.inv(weights.r.at(0.0))

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        h_d, dh_d = reference.sample(t)
        g = dq.mul(dq.conj(h_d), dh_d)
        A, c = dq.hminus(g), -g
        P, xi = y[:64].reshape(8, 8), y[64:]
        dP = -P @ A - A.T @ P + P @ rinv @ P - weights.q.at(t)
        return np.concatenate([dP.ravel(), -A.T @ xi + P @ rinv @ xi - P @ c])

    n = round(horizon / step)
    t = np.arange(n + 1) * step
    ys = np.empty((n + 1, 72))
    y = np.concatenate([weights.S.ravel(), np.zeros(8)])
    knots = weights.q.times[(weights.q.times > 0) & (weights.q.times < horizon)]
    breaks = [horizon, *sorted(knots, reverse=True), 0.0]
    for t0, t1 in itertools.pairwise(breaks):
        sel = np.flatnonzero((t <= t0 + 1e-12) & (t >= t1 - 1e-12))[::-1]
        sol = solve_ivp(rhs, (t0, t1), y, method="LSODA", t_eval=t[sel], rtol=rtol, atol=atol)
        assert sol.success, sol.message
        ys[sel] = sol.y.T
        y = sol.y[:, -1]
    return ys[:, :64].reshape(-1, 8, 8), ys[:, 64:]
