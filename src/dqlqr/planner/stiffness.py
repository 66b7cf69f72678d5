r"""How stiff the Riccati equation is for given weights, and whether a fixed step can solve it.

Linearised about its solution, the Riccati equation of Eq. (13) relaxes a perturbation
``dP`` as ``d(dP)/ds = -(dP M + M^T dP)`` (``s = t_f - t``, ``M = R^-1 P - A``): its modes decay
at the rates ``mu_i + mu_j`` of pairs of eigenvalues of ``M``. Near the steady state
``P R^-1 P = Q`` (the reference's own ``A`` is small beside it) the eigenvalues of ``R^-1 P``
are ``sqrt(lambda(Q R^-1))``, and at ``t_f`` they are those of ``S R^-1``. So the fastest rate is

    ``rate = 2 max( sqrt(max_t lambda_max(Q(t) R(t)^-1)),  lambda_max(S R(t_f)^-1) )``  (1/s).

An explicit fixed-step method is stable on a mode ``-rate`` only while ``step * rate`` stays
inside its stability interval: ``2`` for forward Euler (the paper's finite difference:
``P_k = P_{k+1} - step Pdot`` multiplies the mode by ``1 - step rate``), ``2.785`` for the
classic fourth-order Runge-Kutta. Past that the solution oscillates with growing amplitude
into garbage, then to NaN (with the paper's ``Q`` ramp, ``step = 1 ms``, ``euler`` returns
``P`` 50% off at ``step rate = 2.2`` and NaN at ``r = 1e-7``, ``step rate = 6.3``). The paper's
``r = 0.001`` gives ``step rate = 0.001 * 2 sqrt(1000) = 0.063``.

``lambda_max(Q R^-1)`` is the largest ``v^T Q v / v^T R v``. Between two knots of ``Q`` and ``R``
both are linear in ``t``, and for each ``v`` that ratio is a linear-fractional function of ``t``,
monotone on the segment, so its maximum over ``t`` is at a knot or an end of the horizon:
checking those points is exact.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError, RunError
from dqlqr.grid import chunks
from dqlqr.weights import Weights

Array = NDArray[np.float64]

#: ``step * rate`` at which each fixed-step solver stops being stable (the real-axis end of
#: its stability region). ``"lsoda"`` adapts its method and step, so it has none.
STABILITY_LIMITS: dict[str, float] = {"euler": 2.0, "rk4": 2.785}


def riccati_rate(weights: Weights, horizon: float) -> tuple[float, float, str]:
    """``(rate, t, term)``: the fastest relaxation rate of the module docstring (1/s), and where.

    ``t`` is the time in ``[0, horizon]`` where ``lambda_max(Q R^-1)`` peaks and ``term`` is
    ``"2 sqrt(lambda_max(Q R^-1))"``, or ``t = horizon`` and ``"2 lambda_max(S R^-1)"`` when
    the terminal weight sets the rate.
    """
    tf = float(horizon)
    knots = np.union1d(weights.q.times, weights.r.times)
    if weights.rate is not None:
        knots = np.union1d(knots, weights.rate.times)
    times = np.union1d(knots[(knots > 0.0) & (knots < tf)], [0.0, tf])
    if weights.rate is not None:
        return _rate_law_rate(weights, times)
    Q = weights.q.at(times)
    L = np.linalg.cholesky(weights.r.at(times))
    # L^-1 Q L^-T has the eigenvalues of Q R^-1 and is symmetric
    Li = np.linalg.inv(L)
    lam = np.linalg.eigvalsh(Li @ Q @ np.swapaxes(Li, -1, -2))[:, -1]
    i = int(np.argmax(lam))
    rate_q = 2.0 * float(np.sqrt(max(lam[i], 0.0)))
    Lf = Li[-1]
    lam_s = float(np.linalg.eigvalsh(Lf @ weights.S @ Lf.T)[-1])
    rate_s = 2.0 * max(lam_s, 0.0)
    if rate_s > rate_q:
        return rate_s, tf, "2 lambda_max(S R^-1)"
    return rate_q, float(times[i]), "2 sqrt(lambda_max(Q R^-1))"


def _rate_law_rate(weights: Weights, times: Array) -> tuple[float, float, str]:
    r"""The rate law's :func:`riccati_rate`: its Hamiltonian's eigenvalues ``lambda`` solve
    ``W lambda^4 - R lambda^2 + Q = 0`` for scalar weights, so
    ``|lambda|^2 <= max(R/W, sqrt(Q/W)) <= lambda_max(R W^-1) + sqrt(lambda_max(Q W^-1))``
    (the sum: a bound also when the matrices do not commute, to first order), and the rate is
    ``2 |lambda|``. The terminal weight ``S_z = diag(S, 0)`` acts on ``e`` only, which has no
    direct input: it sets no faster mode."""
    assert weights.rate is not None
    L = np.linalg.cholesky(weights.rate.at(times))
    Li = np.linalg.inv(L)
    LiT = np.swapaxes(Li, -1, -2)
    lam_q = np.linalg.eigvalsh(Li @ weights.q.at(times) @ LiT)[:, -1]
    lam_r = np.linalg.eigvalsh(Li @ weights.r.at(times) @ LiT)[:, -1]
    mod2 = lam_r + np.sqrt(np.maximum(lam_q, 0.0))
    i = int(np.argmax(mod2))
    return (
        2.0 * float(np.sqrt(mod2[i])),
        float(times[i]),
        "2 sqrt(lambda_max(R W^-1) + sqrt(lambda_max(Q W^-1)))",
    )


def check_step(solver: str, weights: Weights, horizon: float, step: float) -> None:
    """Refuse a fixed step too large for the weights (module docstring).

    Raises
    ------
    InputError
        If ``step * rate >= STABILITY_LIMITS[solver]``; the message gives the rate, where it
        peaks, and suggests ``solver = "lsoda"`` or the largest step that is stable and
        divides the horizon.
    """
    limit = STABILITY_LIMITS.get(solver)
    if limit is None:
        return
    rate, where, term = riccati_rate(weights, horizon)
    if step * rate < limit:
        return
    suggested = _suggest_step(horizon, limit / rate)
    raise InputError.about(
        "step",
        f"{step:g} s is too large for solver {solver!r} with these weights: the Riccati "
        f"equation relaxes at up to {rate:.4g} 1/s ({term} at t = {where:g} s), and "
        f"{solver!r} is stable only for step * rate < {limit:g}, got "
        f'{step * rate:.3g}. Use solver "lsoda" (stiff-stable, any r), or a step of '
        f"{suggested:.6g} s (stable, and it divides the horizon {horizon:g} s), or a larger r",
    )


def _suggest_step(horizon: float, bound: float) -> float:
    """A step below ``bound`` that divides ``horizon``: a round one (1, 2 or 5 times a power of
    ten) if there is one within a factor of 10 of ``bound``, else ``horizon / n``."""
    k = int(np.floor(np.log10(bound)))
    for e in (k, k - 1):
        for m in (5.0, 2.0, 1.0):
            s = m * 10.0**e
            n = round(horizon / s)
            if s < bound and n >= 1 and abs(n * s - horizon) <= 1e-9 * max(1.0, horizon):
                return s
    return horizon / (int(np.floor(horizon / bound)) + 1)


# ------------------------------------------------------------------ the sampled closed loop

#: ``step * gain`` at which the sampled closed loop stops being stable. The joints follow
#: ``qdot_k`` for one step (forward Euler), so the error obeys ``e_{k+1} = (I - step G) e_k``
#: (``G = R^-1 P`` for LQR, ``k I`` for K and K+FF, plus the reference's small ``A``): each mode
#: is multiplied by ``1 - step g``, which grows in size once ``step g >= 2``.
CLOSED_LOOP_LIMIT = 2.0


#: ``|P_upper| @ _ROW_OF_PACKED`` are the row sums of ``|P|`` from its packed upper triangle.
_ROW_OF_PACKED = np.zeros((36, 8))
for _n, (_i, _j) in enumerate(zip(*np.triu_indices(8), strict=True)):
    _ROW_OF_PACKED[_n, _i] = 1.0
    if _i != _j:
        _ROW_OF_PACKED[_n, _j] = 1.0

#: Eigenvalue problems solved at once while searching for the largest gain.
_EIG_BATCH = 32


def max_feedback_gain(schedule: Any, at_least: float = 0.0) -> tuple[float, float]:
    """``(g, t)``: the largest eigenvalue of ``R_k^-1 P_k`` over a schedule's grid, and where.

    With ``at_least``, only gains of at least that much are looked for: ``(0.0, 0.0)`` says
    that none is (cheaply, when the bound below settles it everywhere).

    ``R^-1 P`` is similar to the symmetric ``R^-1/2 P R^-1/2 >= 0``, so its eigenvalues are
    real and non-negative, and its largest row sum of magnitudes bounds them from above; the
    eigenvalues are computed only where that bound is not already small enough to settle it.
    """
    best, where = 0.0, 0.0
    floor = float(at_least)
    rinv = schedule.Rinv_constant
    scale = None if rinv is None else float(np.abs(rinv).sum(axis=1).max())
    for sl in chunks(schedule.n_steps + 1):
        if scale is not None:  # ||R^-1 P|| <= ||R^-1|| ||P|| (max row sums), from packed P
            bound = scale * (np.abs(schedule.P_upper[sl]) @ _ROW_OF_PACKED).max(axis=1)
            G = None
        else:
            G = schedule.gains(sl)
            bound = np.abs(G).sum(axis=2).max(axis=1)
        # the steps by decreasing bound, in batches, until no bound can beat the best
        order = np.argsort(-bound)
        for lo in range(0, order.size, _EIG_BATCH):
            idx = order[lo : lo + _EIG_BATCH]
            idx = idx[(bound[idx] > best) & (bound[idx] >= floor)]
            if not idx.size:
                break
            Gi = G[idx] if G is not None else schedule.gains(np.arange(sl.start, sl.stop)[idx])
            lam = np.abs(np.linalg.eigvals(Gi)).max(axis=1)
            i = int(np.argmax(lam))
            if lam[i] > best and lam[i] >= floor:
                best, where = float(lam[i]), float(schedule.t[sl][idx[i]])
    return best, where


def max_rate_gain(schedule: Any, at_least: float = 0.0) -> tuple[float, float]:
    """``(g, t)``: the rate law's largest eigenvalue of ``W_k^-1 P_uu,k`` over the grid, and
    where: its command obeys ``u_k = (I - step W^-1 P_uu) u_{k-1} + ...``, so the sampled loop
    needs ``step g < 2`` (:func:`check_closed_loop`). With ``at_least``, only gains of at least
    that much are looked for (:func:`max_feedback_gain`): the largest row sum of magnitudes
    bounds the eigenvalues, and settles the steps where it is below ``at_least``."""
    best, where = 0.0, 0.0
    for sl in chunks(schedule.n_steps + 1):
        G = schedule.gains(sl)[:, :, 8:]
        bound = np.abs(G).sum(axis=2).max(axis=1)
        idx = np.flatnonzero((bound >= at_least) & (bound > best))
        if not idx.size:
            continue
        lam = np.abs(np.linalg.eigvals(G[idx])).max(axis=1)
        i = int(np.argmax(lam))
        if lam[i] > best and lam[i] >= at_least:
            best, where = float(lam[i]), float(schedule.t[sl][idx[i]])
    return best, where


def check_closed_loop(gain: float, step: float, what: str) -> None:
    """Refuse a feedback gain the sampled closed loop cannot follow at this step.

    Raises
    ------
    RunError
        If ``step * gain >= CLOSED_LOOP_LIMIT``: the run would diverge (or, in the joint
        speeds' and the pseudo-inverse's saturation, chatter into garbage). The message says
        which gain and suggests a step.
    """
    if not step * gain >= CLOSED_LOOP_LIMIT:
        return
    raise RunError(
        f"the closed loop would diverge: the joints follow each command for {step:g} s, and the "
        f"feedback gain {what} = {gain:.4g} 1/s needs step * gain < {CLOSED_LOOP_LIMIT:g}, got "
        f"{step * gain:.3g}; use a step below {CLOSED_LOOP_LIMIT / gain:.3g} s or a smaller gain"
    )
