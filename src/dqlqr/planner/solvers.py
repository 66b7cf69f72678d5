r"""The Riccati and feed-forward equations (Eq. (13)) solved backwards into a schedule.

``plan`` and ``plan_many`` integrate ``P`` and ``xi`` from ``P(t_f) = S``, ``xi(t_f) = 0`` with
the paper's finite difference (``"euler"``), classic Runge-Kutta (``"rk4"``) or LSODA
(``"lsoda"``, adaptive, for stiff weights).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError, RunError
from dqlqr.grid import CHUNK, Grid, chunks
from dqlqr.planner.dynamics import (
    ModelledDisturbance,
    dynamics_on,
    error_dynamics,
    error_dynamics_on,
    riccati_rhs,
)
from dqlqr.planner.schedule import (
    FORMAT_VERSION,
    IU0,
    IU1,
    PACK,
    Schedule,
    describe_object,
    disturbance_hash,
    packing,
    sample_hash,
    weights_hashes,
)
from dqlqr.planner.stiffness import check_step
from dqlqr.trajectory import Trajectory
from dqlqr.weights import Weights

Array = NDArray[np.float64]


#: The Riccati solvers :func:`plan` knows.
SOLVERS = ("euler", "rk4", "lsoda")


#: LSODA's step limit between two output times (odeint's ``mxstep``): in effect none, as in
#: :func:`scipy.integrate.solve_ivp`; a failing solve ends on its step-size test instead.
_LSODA_MAX_STEPS = 1_000_000_000


#: The lsoda solver's interpolation error of ``A, c``, as a fraction of ``rtol``; the most
#: memory its coefficients take when it refines the grid for that (the plan's own grid may
#: take more: 256 bytes a step, 2.3 kB with a disturbance); the fewest intervals it uses.
_SPLINE_RTOL = 1e-3


_SPLINE_BYTES = 2**26


_SPLINE_MIN = 16


#: Below this relative interpolation error rounding dominates: no refinement for it.
_SPLINE_FLOOR = 1e-14


#: The most samples a second for a reference that is only piecewise smooth: on a spline through
#: 10 ms samples the plan's error stops falling at about 1600 a second (the estimate, taken at
#: the knots, keeps falling without it mattering).
_ROUGH_PER_SECOND = 4000


_EYE8 = np.eye(8, dtype=bool)


_HALF_EYE8 = 0.5 * np.eye(8)


#: The most bytes the per-run data of one block of euler steps take (the block's results
#: and, when they differ between the runs, its ``Q`` and ``R^{-1}``): a few MB, in cache
#: (unless that is not even 16 steps: the results of so many runs take far more anyway).
_EULER_BLOCK_BYTES = 2**22


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """Pin BLAS to one thread inside the block (the libraries loaded when it is entered).

    The planner multiplies thousands of 8x8 matrices; for such sizes the thread hand-off of a
    multi-threaded BLAS costs more than the arithmetic (see the ecosystem notes). Entering
    costs about 1 ms.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _inverse(R: Array) -> Array:
    """Symmetric ``R^-1`` of a batch; one inversion when all ``R`` are the same."""
    if R.ndim == 3 and R.shape[0] > 1 and np.all(R == R[0]):
        return np.broadcast_to(_inverse(R[0]), R.shape).copy()
    ri = np.linalg.inv(R)
    return np.asarray(0.5 * (ri + np.swapaxes(ri, -1, -2)), dtype=np.float64)


def plan(
    trajectory: Trajectory,
    weights: Weights,
    horizon: float,
    step: float,
    solver: str = "euler",
    disturbance: ModelledDisturbance | None = None,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> Schedule:
    r"""Solve Eq. (13) backwards over ``[0, horizon]`` into a :class:`Schedule`.

    .. math::

        \dot P = -P A - A^T P + P R^{-1} P - Q, \quad P(t_f) = S; \qquad
        \dot \xi = -A^T \xi + P R^{-1} \xi - P c, \quad \xi(t_f) = 0,

    on the grid ``t_k = k * step``, ``k = 0..N``, ``N = round(horizon / step)``, with ``A`` and
    ``c`` of :func:`error_dynamics` (plus the disturbance terms, if any).

    Parameters
    ----------
    trajectory
        The reference ``h_d(t)``; must cover ``[0, horizon]``.
    weights
        ``S``, ``Q(t)``, ``R(t)``.
    horizon, step
        Final time ``t_f`` and grid step ``tau``, in seconds; ``step`` must divide ``horizon``.
    solver
        ``"euler"``: the paper's backward finite difference (Section III-A),
        ``P_k = P_{k+1} - tau Pdot(t_{k+1}, P_{k+1})``, first order, explicit: it needs roughly
        ``tau * 2 sqrt(q / r) < 2`` to be stable.
        ``"rk4"``: classic fourth-order Runge-Kutta backwards on the same grid (the reference
        is sampled at the midpoints too).
        ``"lsoda"``: LSODA (:func:`scipy.integrate.odeint`, the ODEPACK code that
        :func:`scipy.integrate.solve_ivp` also runs; it switches to a stiff method when
        needed, with the analytic Jacobian), on the 36 upper-triangle entries of ``P`` plus
        ``xi``, restarted at every knot of ``Q`` and ``R``, ``A`` and ``c`` interpolated to
        ``rtol / 1000`` of their size; accurate also for small ``r``.
    disturbance
        A modelled disturbance adding ``(dA, dc)`` to the error dynamics, or None.
    rtol, atol
        Tolerances of ``"lsoda"``, both finite and ``> 0`` (ignored by the others).

    Raises
    ------
    InputError
        For a bad horizon, step, solver name or tolerance, or a step too large for the
        weights with a fixed-step solver (``step * 2 sqrt(lambda_max(Q R^-1)) >= 2`` for
        ``"euler"``, ``2.785`` for ``"rk4"``; see :mod:`dqlqr.planner.stiffness`), before any work.
    TrajectoryError
        If the trajectory does not cover the horizon.
    RunError
        If the solution is not finite (the Riccati equation too stiff for the solver and
        step) or LSODA fails.
    """
    if solver not in SOLVERS:
        raise InputError.about("solver", f"expected one of {', '.join(SOLVERS)}, got {solver!r}")
    grid = Grid.of(horizon, step)
    n, t = grid.n, grid.t
    trajectory.check_covers(float(t[-1]))
    check_step(solver, weights, float(t[-1]), float(step))
    if solver == "lsoda":
        _check_tolerances(rtol, atol)
        # load scipy (and its own BLAS) before pinning, so the pin covers it
        import scipy.integrate  # noqa: F401
    with single_blas_thread():
        return _plan_many(
            trajectory,
            [weights],
            disturbance,
            n,
            t,
            float(step),
            float(horizon),
            solver,
            rtol,
            atol,
        )[0]


def plan_window(
    trajectory: Trajectory,
    weights: Weights,
    start: float,
    end: float,
    step: float,
    solver: str = "euler",
    disturbance: ModelledDisturbance | None = None,
) -> Schedule:
    r"""Eq. (13) backwards over the window ``[start, end]``, from ``P(end) = S``, ``xi(end) = 0``.

    The receding horizon's replan (:mod:`dqlqr.planner.receding`): the grid is
    ``start + k step``, ``k = 0..M``, ``M = round((end - start) / step)``, and the schedule's
    times are relative to ``start`` (its ``t_0 = 0``; ``meta["window"]`` is ``[start, end]``).
    ``"euler"`` and ``"rk4"`` only (the lsoda solver's interpolant of ``A, c`` is built for
    ``[0, t_f]``). Nothing is hashed: a window is planned and played in the same run. With the
    same grid points, a window ending at the horizon is the tail of :func:`plan`'s schedule
    (to rounding: ``start + k step`` and ``(j + k) step`` may differ in the last bit).

    Raises
    ------
    InputError
        For another solver, or a window of less than one step.
    RunError
        If the solution is not finite.
    """
    if solver not in ("euler", "rk4"):
        raise InputError.about(
            "solver", f"a receding-horizon window is planned with 'euler' or 'rk4', got {solver!r}"
        )
    m = round((end - start) / step)
    if m < 1:
        raise InputError.about(
            "window", f"[{start:g}, {end:g}] s is shorter than one step of {step:g} s"
        )
    t: Array = np.asarray(start + np.arange(m + 1) * step, dtype=np.float64)
    h_d, dh_d = trajectory.sample(t)
    with np.errstate(over="ignore", invalid="ignore"):
        if solver == "euler":
            P_up, xis = _euler(m, _sampled(t, h_d, dh_d, disturbance, step), [weights], step)
            P_up, xi = P_up[0], xis[0]
        else:
            A, c = error_dynamics_on(t, h_d, dh_d, disturbance)
            tm = t[:-1] + 0.5 * step
            _, _, Am, cm = dynamics_on(trajectory, disturbance, tm)
            P, xi = _rk4_family(weights, t, A, c, tm, Am, cm, step)
            i0, i1, _ = packing(weights.dim)
            P_up = P[:, i0, i1]
    rinv_const, rinv_up = _rinv_parts(weights, t)
    offset = None
    if weights.feedforward and weights.rate is None:
        offset = error_dynamics_on(t, h_d, dh_d, disturbance)[1]
    return _window_schedule(
        t, start, end, P_up, xi, solver, step, weights.describe(), rinv_const, rinv_up, offset
    )


def _window_schedule(
    t: Array,
    start: float,
    end: float,
    P_up: Array,
    xi: Array,
    solver: str,
    step: float,
    weights_meta: Any,
    rinv_const: Array | None,
    rinv_up: Array | None,
    offset: Array | None = None,
) -> Schedule:
    """The schedule of a window on the grid ``t`` (checked finite), its times from ``start``;
    ``offset`` the feed-forward law's ``c`` there."""
    if not (np.isfinite(P_up).all() and np.isfinite(xi).all()):
        raise RunError(
            f"solver {solver!r} diverged in the window [{start:g}, {end:g}] s: P or xi is not "
            f"finite; the Riccati equation is too stiff for this step ({step:g} s)"
        )
    m = t.size - 1
    meta = {
        "format_version": FORMAT_VERSION,
        "solver": solver,
        "step": step,
        "horizon": m * step,
        "n_steps": m,
        "window": [float(start), float(end)],
        "weights": weights_meta,
    }
    rel = np.asarray(t - start, dtype=np.float64)
    return Schedule.from_upper(rel, P_up, xi, rinv_const, rinv_up, meta, offset)


class WindowTerms:
    r"""What the receding-horizon windows on one grid share, computed once per grid point.

    Windows replanned every ``R`` overlap in all but ``R`` of their steps, and the euler
    recursion's data at a grid point ``i`` (``t_i = i step``) do not depend on the window:
    the first eight rows of ``tau A_a(t_i) + I/2`` (from the reference and the disturbance)
    and ``tau Q(t_i)``. They are computed when a window first asks for them, at least
    :attr:`chunk` points at a time (never past the horizon point ``n``), and dropped once they
    are behind the window asked for; the weights' description and a constant ``R^{-1}`` once.
    :meth:`plan` is then :func:`plan_window` (``"euler"``) over the grid points
    ``first .. last``, with the times ``t_i = i step`` of the full-horizon grid
    (:func:`plan_window`'s ``start + k step`` may differ from them in the last bit). Safe to
    call from several threads.

    Only for a reference whose samples do not change: a
    :class:`~dqlqr.streaming.StreamingReference`'s spline moves near its newest sample as
    samples arrive, so its windows are planned by :func:`plan_window` from fresh samples.
    """

    #: Grid points computed at once.
    chunk = 256

    def __init__(
        self,
        trajectory: Trajectory,
        weights: Weights,
        step: float,
        n: int,
        disturbance: ModelledDisturbance | None = None,
    ) -> None:
        self.trajectory, self.weights, self.disturbance = trajectory, weights, disturbance
        self.step, self.n = float(step), int(n)
        self._meta = weights.describe()
        rr = weights.r if weights.rate is None else weights.rate  # the rate law's: W^-1
        self._rinv_const = _inverse(rr.values[0]) if rr.is_constant else None
        self._offset = weights.feedforward and weights.rate is None
        # the grid points base .. base + len - 1 computed so far: t, rows, tau Q; replaced,
        # never written, so that a window planned meanwhile keeps its views
        empty = np.empty(0)
        self._have: tuple[int, Array, Array, Array] = (0, empty, empty.reshape(0, 8, 9),
                                                        empty.reshape(0, 8, 8))  # fmt: skip
        self._lock = threading.Lock()

    @property
    def held(self) -> tuple[int, int]:
        """The grid points whose data are held, ``(first, last)`` (``last < first``: none)."""
        base, t = self._have[:2]
        return base, base + t.size - 1

    def _points(self, lo: int, hi: int) -> tuple[Array, Array, Array]:
        """``t``, rows and ``tau Q`` at the grid points ``lo .. hi - 1``."""
        t: Array = np.asarray(np.arange(lo, hi) * self.step, dtype=np.float64)
        h_d, dh_d = self.trajectory.sample(t)
        A, c = error_dynamics_on(t, h_d, dh_d, self.disturbance)
        tq: Array = np.multiply(self.weights.q.at(t), self.step)
        return t, euler_rows(A, c, self.step), tq

    def window(self, first: int, last: int) -> tuple[Array, Array, Array]:
        """``t``, rows and ``tau Q`` at the grid points ``first .. last`` (read-only views)."""
        if not 0 <= first < last <= self.n:
            raise InputError.about(
                "window", f"expected grid points 0 <= first < last <= {self.n}, got {first}, {last}"
            )
        with self._lock:
            base, *arrays = self._have
            end = base + arrays[0].size
            if first < base or last >= end:
                if first < base or first >= end:  # a jump: start afresh from the window
                    base, end, arrays = first, first, [a[:0] for a in arrays]
                else:  # drop what is behind the window, add chunks up to its end
                    arrays = [a[first - base :] for a in arrays]
                    base = first
                new = self._points(end, min(max(last + 1, end + self.chunk), self.n + 1))
                arrays = [np.concatenate([a, b]) for a, b in zip(arrays, new, strict=True)]
                for a in arrays:
                    a.setflags(write=False)
                self._have = (base, arrays[0], arrays[1], arrays[2])
        sl = slice(first - base, last + 1 - base)
        return arrays[0][sl], arrays[1][sl], arrays[2][sl]

    def plan(self, first: int, last: int) -> Schedule:
        """Eq. (13) by euler over the grid points ``first .. last`` from ``P = S``, ``xi = 0``."""
        t, rows, tq = self.window(first, last)

        def data(lo: int, hi: int) -> tuple[Array, Array, Array | None]:
            return rows[lo + 1 : hi + 1], t[lo + 1 : hi + 1], tq[lo + 1 : hi + 1]

        m = last - first
        with np.errstate(over="ignore", invalid="ignore"):
            P_up, xis = _euler(m, data, [self.weights], self.step)
        rinv_const, rinv_up = (
            (self._rinv_const, None)
            if self._rinv_const is not None
            else _rinv_parts(self.weights, t)
        )
        # the feed-forward law's c: the rows' last column is tau c
        offset = rows[:, :, 8] / self.step if self._offset else None
        return _window_schedule(
            t, first * self.step, last * self.step, P_up[0], xis[0], "euler", self.step,
            self._meta, rinv_const, rinv_up, offset,
        )  # fmt: skip


def plan_many(
    trajectory: Trajectory,
    weights: Sequence[Weights],
    horizon: float,
    step: float,
    solver: str = "euler",
    disturbance: ModelledDisturbance | None = None,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> list[Schedule]:
    """:func:`plan` for several weights on one trajectory: ``[plan(trajectory, w, ...) ...]``.

    The reference is sampled once and, with ``"euler"``, the recursions run side by side in one
    loop (each product a batch), which costs little more than one plan. Each schedule equals
    the one :func:`plan` gives (to rounding: the batched products may round differently).
    """
    if solver not in SOLVERS:
        raise InputError.about("solver", f"expected one of {', '.join(SOLVERS)}, got {solver!r}")
    weights = list(weights)
    if not weights:
        raise InputError.about("weights", "expected at least one Weights")
    grid = Grid.of(horizon, step)
    n, t = grid.n, grid.t
    trajectory.check_covers(float(t[-1]))
    for w in weights:
        check_step(solver, w, float(t[-1]), float(step))
    if solver == "lsoda":
        _check_tolerances(rtol, atol)
        import scipy.integrate  # noqa: F401
    with single_blas_thread():
        return _plan_many(
            trajectory, weights, disturbance, n, t, float(step), float(horizon), solver, rtol, atol
        )


def _check_tolerances(rtol: float, atol: float) -> None:
    """Refuse an ``rtol`` or ``atol`` of ``"lsoda"`` that is not a finite number > 0."""
    for name, tol in (("rtol", rtol), ("atol", atol)):
        try:
            ok = math.isfinite(float(tol)) and float(tol) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError.about(
                name, f"expected a finite tolerance > 0 for solver 'lsoda', got {tol!r}"
            )


def _plan_many(
    trajectory: Trajectory,
    weights: list[Weights],
    disturbance: ModelledDisturbance | None,
    n: int,
    t: Array,
    step: float,
    horizon: float,
    solver: str,
    rtol: float,
    atol: float,
) -> list[Schedule]:
    """The body of :func:`plan` and :func:`plan_many`: checked grid, BLAS pinned."""
    h_d, dh_d = trajectory.sample(t)
    results: list[tuple[Array, Array]] = [(np.empty(0), np.empty(0))] * len(weights)
    # one solve per member of the LQR family (the paper's weights: one group, as before)
    groups: dict[tuple[int, bool], list[int]] = {}
    for i, w in enumerate(weights):
        groups.setdefault((w.dim, w.feedforward), []).append(i)
    with np.errstate(over="ignore", invalid="ignore"):
        for members in groups.values():
            ws = [weights[i] for i in members]
            if solver == "euler":
                P_up, xis = _euler(n, _sampled(t, h_d, dh_d, disturbance, step), ws, step)
                solved = [(P_up[i], xis[i]) for i in range(len(ws))]
            elif solver == "rk4":
                A, c = error_dynamics_on(t, h_d, dh_d, disturbance)
                tm = t[:-1] + 0.5 * step
                _, _, Am, cm = dynamics_on(trajectory, disturbance, tm)
                solved = []
                for w in ws:
                    P, xi = _rk4_family(w, t, A, c, tm, Am, cm, step)
                    i0, i1, _ = packing(w.dim)
                    solved.append((P[:, i0, i1], xi))
            else:
                solved = _lsoda(trajectory, ws, disturbance, t, h_d, dh_d, rtol, atol)
            for i, r in zip(members, solved, strict=True):
                results[i] = r
    offset = None
    if any(w.feedforward and w.dim == 8 for w in weights):
        offset = error_dynamics_on(t, h_d, dh_d, disturbance)[1]

    common: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "trajectory": trajectory.describe(),
        "disturbance": describe_object(disturbance),
        "solver": solver,
        "solver_options": {"rtol": rtol, "atol": atol} if solver == "lsoda" else {},
        "step": step,
        "horizon": horizon,
        "n_steps": n,
        "reference_hash": sample_hash(h_d, dh_d),
        "disturbance_hash": disturbance_hash(disturbance, trajectory, t),
    }
    schedules = []
    hashes = weights_hashes(weights, t)
    for w, (P_up, xi), digest in zip(weights, results, hashes, strict=True):
        bad = ~(np.isfinite(P_up).all(axis=1) & np.isfinite(xi).all(axis=1))
        if bad.any():
            k = int(np.flatnonzero(bad)[-1])
            raise RunError(
                f"solver {solver!r} diverged: P or xi is not finite at t = {t[k]:g} s "
                f"(integrating backwards from {t[-1]:g} s); the Riccati equation is too stiff "
                f"for this step ({step:g} s): use solver 'lsoda' or a smaller step"
            )
        meta = {**common, "weights": w.describe(), "weights_hash": digest}
        rinv_const, rinv_up = _rinv_parts(w, t)
        off = offset if w.feedforward and w.dim == 8 else None
        schedules.append(Schedule.from_upper(t, P_up, xi, rinv_const, rinv_up, meta, off))
    return schedules


def _rinv_parts(w: Weights, t: Array) -> tuple[Array | None, Array | None]:
    """``R^{-1}`` on the grid (the rate law's ``W^{-1}``): ``(constant (8, 8), None)`` or
    ``(None, upper triangles)``."""
    r = w.r if w.rate is None else w.rate
    if r.is_constant:
        return _inverse(r.values[0]), None
    out = np.empty((t.size, 36))
    for sl in chunks(t.size):
        out[sl] = _inverse(r.at(t[sl]))[:, IU0, IU1]
    return None, out


def _rk4_family(
    w: Weights, t: Array, A: Array, c: Array, tm: Array, Am: Array, cm: Array, step: float
) -> tuple[Array, Array]:
    """:func:`_rk4` for one member of the family: the paper's matrices, ``c = 0`` for the
    feed-forward law, the lifted ``A_z, c_z, Q_z, M`` and linear term for the rate law."""
    if w.rate is None:
        if w.feedforward:
            c, cm = np.zeros_like(c), np.zeros_like(cm)
        Q, Rinv = w.q.at(t), _inverse(w.r.at(t))
        Qm, Rinvm = w.q.at(tm), _inverse(w.r.at(tm))
        return _rk4(A, c, Q, Rinv, Am, cm, Qm, Rinvm, w.S, step)
    S = np.zeros((16, 16))
    S[:8, :8] = w.S

    def lifted(tt: Array, a: Array, cc: Array) -> tuple[Array, ...]:
        az = np.zeros((tt.size, 16, 16))
        az[:, :8, :8] = a
        az[:, :8, 8:] = np.eye(8)
        cz = np.zeros((tt.size, 16))
        cz[:, :8] = cc
        qa = rate_q(w, tt, cc if w.feedforward else None)
        mz = np.zeros((tt.size, 16, 16))
        assert w.rate is not None
        mz[:, 8:, 8:] = _inverse(w.rate.at(tt))
        return az, cz, qa[:, :16, :16], mz, qa[:, :16, 16]

    az, cz, qz, mz, lz = lifted(t, A, c)
    azm, czm, qzm, mzm, lzm = lifted(tm, Am, cm)
    return _rk4(az, cz, qz, mz, azm, czm, qzm, mzm, S, step, lz, lzm)


#: The data of the euler steps ``k = lo .. hi - 1`` of a grid (the points ``k + 1``), asked for a
#: block at a time as ``data(lo, hi)``: the first eight rows of ``tau A_a + I/2`` ``(m, 8, 9)``,
#: the times ``(m,)`` and, for a single weight when known, ``tau Q`` there ``(m, 8, 8)`` (else
#: None: evaluated from the weights).
EulerData = Callable[[int, int], tuple[Array, Array, Array | None]]


def euler_rows(A: Array, c: Array, step: float) -> Array:
    """The first eight rows of ``tau A_a + I/2`` ``(m, 8, 9)`` from ``A`` ``(m, 8, 8)``, ``c``
    ``(m, 8)`` (:func:`_euler`)."""
    aa = np.empty((A.shape[0], 8, 9))
    np.multiply(A, step, out=aa[:, :, :8])
    aa[:, :, :8] += _HALF_EYE8
    np.multiply(c, step, out=aa[:, :, 8])
    return aa


def _sampled(
    t: Array, h_d: Array, dh_d: Array, disturbance: ModelledDisturbance | None, step: float
) -> EulerData:
    """:data:`EulerData` from the reference samples on the grid ``t``."""

    def data(lo: int, hi: int) -> tuple[Array, Array, Array | None]:
        sl = slice(lo + 1, hi + 1)
        A, c = error_dynamics_on(t[sl], h_d[sl], dh_d[sl], disturbance)
        return euler_rows(A, c, step), t[sl], None

    return data


def _euler(
    n: int,
    data: EulerData,
    weights: list[Weights],
    step: float,
) -> tuple[Array, Array]:
    r"""The paper's finite difference backwards: ``Y_k = Y_{k+1} - tau Ydot(t_{k+1}, Y_{k+1})``.

    One step, with ``P = P_{k+1}`` and everything evaluated at ``k + 1``:
    ``P_k = P + tau (P A + A^T P - P R^{-1} P + Q)``,
    ``xi_k = xi + tau (A^T xi - P R^{-1} xi + P c)``.

    Both are one 9x9 recursion: with ``Pa = [[P, xi], [xi^T, b]]``,
    ``Aa = [[A, c], [0, 0]]``, ``Qa = [[Q, 0], [0, 0]]`` and ``M = [[R^{-1}, 0], [0, 0]]``,
    ``Pa_k = Pa + tau (Pa Aa + Aa^T Pa - Pa M Pa + Qa)`` has ``P_k`` and ``xi_k`` as its blocks
    (``b`` never feeds back). It is computed as ``Y + Y^T + tau Qa``, exactly symmetric, with

    .. math:: Y = P_a \bigl(\tau A_a + I/2 - \tfrac{\tau}{2} M P_a\bigr),

    one 9x9 product a step. With a constant diagonal ``R^{-1}`` (the paper's weights) the
    recursion runs on the scaled ``Z = G P_a G``, ``G = diag(g)``, ``g_i^2 = (tau/2) R^{-1}_ii``
    (``g_8^2 = g_0^2``), whose step needs no product with ``M``:

    .. math:: Y_Z = Z \bigl(G^{-1} (\tau A_a + I/2) G - E Z\bigr), \qquad
              Z_k = Y_Z + Y_Z^T + G \tau Q_a G, \qquad E = \mathrm{diag}(1, \dots, 1, 0),

    and ``P_a = G^{-1} Z G^{-1}`` at the end (``G Y G = Y_Z``: the same recursion, rounded
    differently; with ``R^{-1} = rho I`` the scale is one number ``tau rho / 2`` and
    ``G^{-1} A_a G = A_a``). The weights run side by side (a leading batch axis), each run's
    arithmetic its own: a schedule does not depend on the weights beside it (beside a run
    that needs the product with ``M``, a scaled run's is with the identity, which gives its
    rows, bit for bit). The grid has ``n`` steps; its data (:data:`EulerData`) enter a block of
    steps at a time, the block short enough that the per-run data of a block stay within
    :data:`_EULER_BLOCK_BYTES`.

    **The family** (all ``weights`` one member: :func:`family_of`). The feed-forward law's
    plan is the same recursion with ``c = 0`` (so ``xi = 0``). The rate law's state is
    ``z = [e; u]`` (``d = 16``): the data's rows are lifted to those of ``tau A_z + I/2``,
    ``A_z = [[A, I, c], [0, 0, 0]]`` (:func:`lift_rows`), ``Qa = [[Q, 0, 0], [0, R, l],
    [0, l^T, 0]]`` with the linear term ``l = R c`` of the feed-forward rate law (else 0),
    ``M = [[0, 0], [0, W^{-1}]]``: the product ``tau/2 M Pa`` has the command's rows only. The
    same steps on ``(d + 1) x (d + 1)`` matrices; no scaling.

    Returns ``P`` upper triangles ``(B, n + 1, d (d + 1) / 2)`` and ``xi`` ``(B, n + 1, d)``.
    """
    nb = len(weights)
    d, feedforward = family_of(weights)
    if d != 8:
        return _euler_rate(n, data, weights, step, feedforward)
    P_up = np.empty((nb, n + 1, 36))
    xis = np.empty((nb, n + 1, 8))
    # the distinct Q(t) (a sweep over r shares one): each evaluated once a block
    q_list: list[Weights] = []
    q_of = np.empty(nb, dtype=np.intp)
    for i, w in enumerate(weights):
        for u, v in enumerate(q_list):
            if v.q == w.q:
                q_of[i] = u
                break
        else:
            q_of[i] = len(q_list)
            q_list.append(w)
    r_const = all(w.r.is_constant for w in weights)
    # per run: the scale G G^T (ones when not scaled), G^-1 (.) G on the rows of tau Aa + I/2,
    # and the tau/2 R^-1 of the runs that are not scaled (the identity for those that are)
    sigma = np.ones((nb, 9, 9))
    ratio = np.ones((nb, 8, 9))
    half_rinv = np.empty((nb, 8, 8))
    scaled = np.zeros(nb, dtype=bool)
    for i, w in enumerate(weights):
        if not w.r.is_constant:
            continue
        half_rinv[i] = 0.5 * step * _inverse(w.r.values[0])
        if not np.any(half_rinv[i][~_EYE8]):
            scaled[i] = True
            g2 = np.append(np.diagonal(half_rinv[i]), half_rinv[i, 0, 0])
            sigma[i] = np.sqrt(np.multiply.outer(g2, g2))  # exactly rho where all are rho
            ratio[i] = np.sqrt(g2[None, :] / g2[:8, None])  # exactly 1 where all are equal
            half_rinv[i] = np.eye(8)
    product = not scaled.all()  # some run needs tau/2 R^-1 Pa (the others: I Z)
    shared_rows = bool(np.all(ratio == 1.0))
    shared_q = len(q_list) == 1 and bool(np.all(sigma == sigma[0]))
    per_run = 1 + (0 if shared_q else 1) + (0 if r_const else 1) + (0 if shared_rows else 1)
    fits = _EULER_BLOCK_BYTES // (648 * (nb * per_run + len(q_list) + 1))
    block = min(CHUNK, n, max(16, fits))  # 16 steps at least: a block's own work is amortised
    buf = np.empty((block, nb, 9, 9))
    state = np.zeros((nb, 9, 9))  # Z at the end of the block being integrated
    for i, w in enumerate(weights):
        state[i, :8, :8] = w.S
    P_up[:, n] = state[:, IU0, IU1]
    xis[:, n] = 0.0
    state *= sigma
    p = state
    mat = np.zeros((nb, 9, 9))  # G^-1 (tau Aa + I/2) G - tau/2 G^-1 M G^-1 Z; last row (0, .., 1/2)
    mat[:, 8, 8] = 0.5
    top = mat[:, :8, :]
    y = np.empty((nb, 9, 9))
    sigma_up, sigma_xi = sigma[:, IU0, IU1], sigma[:, :8, 8]
    sub, add = np.subtract, np.add
    hi = n
    while hi > 0:
        lo = max(hi - block, 0)
        m = hi - lo
        aa, tc, tq = data(lo, hi)  # aa[j]: the first eight rows of tau Aa + I/2 for P_{lo + j}
        if feedforward:  # the feed-forward law's plan: c = 0
            aa = aa.copy()
            aa[:, :, 8] = 0.0
        if not shared_rows:
            aa = aa[:, None] * ratio  # (m, B, 8, 9)
        # G tau Qa G: (m, 9, 9) when the runs share it, else (m, B, 9, 9)
        if shared_q:
            qz = np.zeros((m, 9, 9))
            if tq is None:
                tq = np.multiply(q_list[0].q.at(tc), step)
            np.multiply(tq, sigma[0, :8, :8], out=qz[:, :8, :8])
        else:
            qa = np.zeros((len(q_list), m, 9, 9))  # tau Qa of each distinct Q
            for u, v in enumerate(q_list):
                if tq is not None and len(q_list) == 1:
                    qa[0, :, :8, :8] = tq
                else:
                    np.multiply(v.q.at(tc), step, out=qa[u, :, :8, :8])
            qz = np.swapaxes(qa[q_of], 0, 1) * sigma
        if not r_const:
            half_rinv_c = np.empty((m, nb, 8, 8))
            for i, w in enumerate(weights):
                half_rinv_c[:, i] = np.eye(8) if scaled[i] else 0.5 * step * _inverse(w.r.at(tc))
        if nb == 1:
            # one weight (a plan, a receding-horizon window): the same arithmetic on 2-d views,
            # the same bits, without the batched matmul's fixed cost (a third of a step here);
            # the views of each step made by iterating (in C), the products by np.dot
            p1, top1, mat1, y1 = p[0], top[0], mat[0], y[0]
            y1t, p8 = y1.T, p1[:8]
            aa = aa if aa.ndim == 3 else aa[:, 0]
            steps = zip(
                aa[::-1], qz[::-1], buf[m - 1 :: -1, 0], buf[m - 1 :: -1, 0, :8], strict=True
            )
            # ndarray.dot, not np.dot: the same BLAS product without np.dot's Python-level
            # dispatcher (0.6 us of a step's 6.5 here)
            if not product:
                for a_j, q_j, out, out8 in steps:
                    sub(a_j, p8, out=top1)
                    p1.dot(mat1, out=y1)
                    add(y1, y1t, out=out)
                    out += q_j
                    p1, p8 = out, out8
            else:
                hr = itertools.repeat(half_rinv[0], m) if r_const else half_rinv_c[::-1, 0]
                for (a_j, q_j, out, out8), r_j in zip(steps, hr, strict=True):
                    r_j.dot(p8, out=top1)
                    sub(a_j, top1, out=top1)
                    p1.dot(mat1, out=y1)
                    add(y1, y1t, out=out)
                    out += q_j
                    p1, p8 = out, out8
        else:
            for j in range(m - 1, -1, -1):
                if not product:
                    np.subtract(aa[j], p[:, :8, :], out=top)
                else:
                    np.matmul(half_rinv if r_const else half_rinv_c[j], p[:, :8, :], out=top)
                    np.subtract(aa[j], top, out=top)
                np.matmul(p, mat, out=y)
                p = buf[j]
                np.add(y, y.transpose(0, 2, 1), out=p)
                p += qz[j]
        P_up[:, lo:hi] = np.swapaxes(buf[:m, :, IU0, IU1], 0, 1)
        xis[:, lo:hi] = np.swapaxes(buf[:m, :, :8, 8], 0, 1)
        if scaled.any():  # P = Z / (g g^T)
            P_up[:, lo:hi] /= sigma_up[:, None]
            xis[:, lo:hi] /= sigma_xi[:, None]
        state[:] = buf[0]
        p = state
        hi = lo
    return P_up, xis


def family_of(weights: Sequence[Weights]) -> tuple[int, bool]:
    """``(d, feedforward)`` shared by ``weights``: the state dimension (8, or 16 with a rate
    weight) and the feed-forward law; InputError when they are not all the same member."""
    kinds = {(w.dim, w.feedforward) for w in weights}
    if len(kinds) != 1:
        raise InputError.about(
            "weights", f"expected one member of the LQR family per solve, got {sorted(kinds)}"
        )
    return kinds.pop()


def lift_rows(aa: Array, step: float) -> Array:
    """The rows ``(m, 16, 17)`` of ``tau A_z + I/2``, ``A_z = [[A, I, c], [0, 0, 0]]``, from
    those ``(m, 8, 9)`` of ``tau A_a + I/2`` (:func:`euler_rows`)."""
    out = np.zeros((aa.shape[0], 16, 17))
    out[:, :8, :8] = aa[:, :, :8]
    out[:, :8, 16] = aa[:, :, 8]
    idx = np.arange(8)
    out[:, idx, 8 + idx] = step
    out[:, 8 + idx, 8 + idx] = 0.5
    return out


def rate_q(weights: Weights, t: Array, c: Array | None) -> Array:
    """``Qa (m, 17, 17)`` of the rate law at ``t``: ``[[Q, 0, 0], [0, R, l], [0, l^T, 0]]``,
    ``l = R c`` for the feed-forward rate law (``c`` (m, 8) given), else 0."""
    qa = np.zeros((t.size, 17, 17))
    qa[:, :8, :8] = weights.q.at(t)
    r = weights.r.at(t)
    qa[:, 8:16, 8:16] = r
    if c is not None:
        lin = (r @ c[..., None])[..., 0]
        qa[:, 8:16, 16] = lin
        qa[:, 16, 8:16] = lin
    return qa


def _euler_rate(
    n: int, data: EulerData, weights: list[Weights], step: float, feedforward: bool
) -> tuple[Array, Array]:
    """:func:`_euler` for the rate law (its docstring, "The family"): ``Y + Y^T + tau Qa`` with
    ``Y = Pa (tau A_z + I/2 - tau/2 M Pa)`` on 17x17 matrices."""
    d = 16
    nb = len(weights)
    iu0, iu1, _ = packing(d)
    P_up = np.empty((nb, n + 1, iu0.size))
    xis = np.empty((nb, n + 1, d))
    w_const = all(w.rate is not None and w.rate.is_constant for w in weights)
    half_w = np.empty((nb, 8, 8))
    if w_const:
        for i, w in enumerate(weights):
            assert w.rate is not None
            half_w[i] = 0.5 * step * _inverse(w.rate.values[0])
    fits = _EULER_BLOCK_BYTES // (8 * (d + 1) ** 2 * (3 * nb + 1))
    block = min(CHUNK, n, max(16, fits))
    buf = np.empty((block, nb, d + 1, d + 1))
    state = np.zeros((nb, d + 1, d + 1))
    for i, w in enumerate(weights):
        state[i, :8, :8] = w.S
    P_up[:, n] = state[:, iu0, iu1]
    xis[:, n] = 0.0
    p = state
    mat = np.zeros((nb, d + 1, d + 1))
    mat[:, d, d] = 0.5
    y = np.empty((nb, d + 1, d + 1))
    hi = n
    while hi > 0:
        lo = max(hi - block, 0)
        m = hi - lo
        aa8, tc, _ = data(lo, hi)
        aa = lift_rows(aa8, step)  # (m, 16, 17)
        # tau Qa of each run, (m, B, 17, 17); tau l = R (tau c), tau c the rows' last column
        qz = np.empty((m, nb, d + 1, d + 1))
        for i, w in enumerate(weights):
            qa = rate_q(w, tc, aa8[:, :, 8] if feedforward else None)
            qa[:, :16, :16] *= step
            qz[:, i] = qa
        if not w_const:
            half_wc = np.empty((m, nb, 8, 8))
            for i, w in enumerate(weights):
                assert w.rate is not None
                half_wc[:, i] = 0.5 * step * _inverse(w.rate.at(tc))
        for j in range(m - 1, -1, -1):
            mat[:, :d, :] = aa[j]
            hw = half_w if w_const else half_wc[j]
            mat[:, 8:16, :] -= hw @ p[:, 8:16, :]
            np.matmul(p, mat, out=y)
            p = buf[j]
            np.add(y, y.transpose(0, 2, 1), out=p)
            p += qz[j]
        P_up[:, lo:hi] = np.swapaxes(buf[:m][:, :, iu0, iu1], 0, 1)
        xis[:, lo:hi] = np.swapaxes(buf[:m, :, :d, d], 0, 1)
        state[:] = buf[0]
        p = state
        hi = lo
    return P_up, xis


def _rk4(
    A: Array,
    c: Array,
    Q: Array,
    Rinv: Array,
    Am: Array,
    cm: Array,
    Qm: Array,
    Rinvm: Array,
    S: Array,
    step: float,
    lin: Array | None = None,
    linm: Array | None = None,
) -> tuple[Array, Array]:
    """Classic RK4 backwards from ``t_{k+1}`` to ``t_k``, midpoint data at ``t_k + step/2``.

    Any state dimension ``d`` (``A`` (n + 1, d, d)); ``lin``, ``linm`` the cost's linear term
    on the grid and at the midpoints (:func:`riccati_rhs`), or None."""
    n, d = A.shape[0] - 1, A.shape[-1]
    P = np.empty((n + 1, d, d))
    xi = np.empty((n + 1, d))
    P[n] = S
    xi[n] = 0.0
    h = -step
    no = [None] * (n + 1)
    ln = no if lin is None else lin
    lm = no if linm is None else linm
    for k in range(n, 0, -1):
        p, x = P[k], xi[k]
        j = k - 1  # midpoint index of [t_{k-1}, t_k]
        k1p, k1x = riccati_rhs(p, x, A[k], c[k], Q[k], Rinv[k], ln[k])
        k2p, k2x = riccati_rhs(
            p + 0.5 * h * k1p, x + 0.5 * h * k1x, Am[j], cm[j], Qm[j], Rinvm[j], lm[j]
        )
        k3p, k3x = riccati_rhs(
            p + 0.5 * h * k2p, x + 0.5 * h * k2x, Am[j], cm[j], Qm[j], Rinvm[j], lm[j]
        )
        k4p, k4x = riccati_rhs(p + h * k3p, x + h * k3x, A[j], c[j], Q[j], Rinv[j], ln[j])
        pn = p + (h / 6.0) * (k1p + 2.0 * (k2p + k3p) + k4p)
        P[j] = 0.5 * (pn + pn.T)
        xi[j] = x + (h / 6.0) * (k1x + 2.0 * (k2x + k3x) + k4x)
    return P, xi


# The lsoda solver's unknowns are y = [P upper triangle (36, the order of IU), xi (8)]; its
# right-hand side works on the 9x9 augmented matrix Pa = [[P, xi], [xi^T, b]] (see _euler).
# _AUG_OF[i, j] is the index in y of Pa[i, j]. The corner b is not an unknown: it reads y[0],
# harmlessly, as it never enters the other entries (M and A_a have a zero last row).
_AUG_OF = np.zeros((9, 9), dtype=np.intp)
_AUG_OF[:8, :8] = PACK
_AUG_OF[:8, 8] = _AUG_OF[8, :8] = 36 + np.arange(8)


# _AUG_AT[k]: the flat 9x9 index of the entry of Pa that y[k] is
_AUG_AT = np.concatenate([IU0 * 9 + IU1, np.arange(8) * 9 + 8])


_AUG_ROW, _AUG_COL = np.divmod(_AUG_AT, 9)


# _AUG_DY[f, k] = d vec(Pa)[f] / d y[k] (0 or 1): an off-diagonal P entry fills two places
_AUG_DY = np.zeros((81, 44))
_AUG_DY[_AUG_AT, np.arange(44)] = 1.0
_AUG_DY[_AUG_COL * 9 + _AUG_ROW, np.arange(44)] = 1.0


_EYE9 = np.eye(9)


def _aug_tables(d: int) -> tuple[Any, ...]:
    """``(AUG_OF, AUG_AT, AUG_ROW, AUG_COL)`` and ``AUG_DY`` of the tables above for a state of
    dimension ``d`` (the tables themselves for 8)."""
    if d == 8:
        return _AUG_OF, _AUG_AT, _AUG_ROW, _AUG_COL, _AUG_DY
    i0, i1, pack = packing(d)
    npk, a = i0.size, d + 1
    of = np.zeros((a, a), dtype=np.intp)
    of[:d, :d] = pack
    of[:d, d] = of[d, :d] = npk + np.arange(d)
    at = np.concatenate([i0 * a + i1, np.arange(d) * a + d])
    row, col = np.divmod(at, a)
    dy = np.zeros((a * a, npk + d))
    dy[at, np.arange(npk + d)] = 1.0
    dy[col * a + row, np.arange(npk + d)] = 1.0
    return of, at, row, col, dy


class AugmentedDynamics:
    r"""``A_a(t) = [[A, c], [0, 0]]`` of Eq. (5) between samples: a cubic, cheap to call.

    ``A`` and ``c`` are linear in a few numbers ``z(t)``: without a disturbance ``z = g =
    \underline h_d^* \dot{\underline h}_d`` (8), ``A = H_8^-(g)``, ``c = -g``; with one,
    ``z = (A, c)`` (72); ``vec A_a = T z`` with a constant ``T`` (81, len z). ``z`` is taken
    on a uniform grid over ``[0, t_f]`` and interpolated by cubic Hermite pieces whose slopes
    are fourth-order central differences of the samples (one-sided at the ends): ``C^1``, and
    built without a linear solve. Its error is ``(1/384) h^4 max |z^{(4)}|``, estimated from
    the samples' fourth differences as ``(1/384) max |Delta^4 z|`` (relative to ``max |z|``)
    and kept below ``rtol / 1000`` (but not below ``1e-14``, where rounding dominates): the
    plan's grid is used when it meets that. Else, when the estimate on every other sample is
    at least 8 times larger (fourth order: ``z`` is smooth at this scale), the samples are
    taken on a grid finer by ``(estimate / target)^(1/4)``, up to :data:`_SPLINE_BYTES` of
    coefficients. When it is not (a reference that is only piecewise smooth, such as a spline
    through recorded samples, whose interpolation converges at second order near its knots;
    or a grid too coarse to tell), finer by ``(estimate / target)^(1/2)``, at least twice per
    step and at most :data:`_ROUGH_PER_SECOND` samples a second (unless the step is finer).
    This is done at most twice, so a grid too coarse to tell is refined once more by the
    rule its finer samples show. A call costs one ``(4,) @ (4, len z)`` and one ``T @ z``
    product.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        disturbance: ModelledDisturbance | None,
        t: Array,
        h_d: Array,
        dh_d: Array,
        rtol: float,
    ) -> None:
        tf = float(t[-1])
        m = n = t.size - 1
        z = self._z(disturbance, t, h_d, dh_d)
        if m < _SPLINE_MIN:
            m = _SPLINE_MIN
            t, z = self._samples(trajectory, disturbance, tf, m)
        target = max(_SPLINE_RTOL * rtol, _SPLINE_FLOOR)
        twice = 2 * n
        most = _SPLINE_BYTES // (32 * z.shape[1])  # (m, 4, len z) float64
        for _ in range(2):
            estimate = self.error_estimate(z)
            if estimate <= target or m >= most:
                break
            if self.error_estimate(z[::2]) >= 8.0 * estimate:  # fourth order: z is smooth here
                finer = math.ceil(m * (estimate / target) ** 0.25)
            else:  # second order, as near the knots of a spline through samples
                finer = math.ceil(m * (estimate / target) ** 0.5)
                finer = min(max(twice, finer), max(twice, math.ceil(_ROUGH_PER_SECOND * tf)))
            finer = min(most, finer)
            if finer <= m:
                break
            m = finer
            t, z = self._samples(trajectory, disturbance, tf, m)
        T = np.zeros((9, 9, z.shape[1]))
        if disturbance is None:
            T[:8, :8] = np.moveaxis(dq.hminus(np.eye(8)), 0, -1)  # H8-(e_k), column k
            T[:8, 8] = -np.eye(8)
        else:
            T[:8, :8, :64] = np.eye(64).reshape(8, 8, 64)
            T[:8, 8, 64:] = np.eye(8)
        self._T = T.reshape(81, -1)
        self._coef = self.hermite(z, tf / m)
        self._knots = t
        self._last = m - 1
        self._per_second = m / tf

    @staticmethod
    def _z(disturbance: ModelledDisturbance | None, t: Array, h_d: Array, dh_d: Array) -> Array:
        """``z`` at the times ``t`` from the reference samples there."""
        if disturbance is None:
            return np.asarray(dq.mul(dq.conj(h_d), dh_d), dtype=np.float64)
        A, c = error_dynamics(h_d, dh_d, disturbance.error_terms(t, h_d))
        return np.concatenate([A.reshape(-1, 64), c], axis=1)

    @classmethod
    def _samples(
        cls, trajectory: Trajectory, disturbance: ModelledDisturbance | None, tf: float, m: int
    ) -> tuple[Array, Array]:
        """The uniform grid of ``m`` intervals over ``[0, t_f]`` and ``z`` on it."""
        fine = np.linspace(0.0, tf, m + 1)
        return fine, cls._z(disturbance, fine, *trajectory.sample(fine))

    @staticmethod
    def error_estimate(z: Array) -> float:
        """``(1/384) max |Delta^4 z| / max |z|``: the interpolation error, relative to ``z``."""
        if z.shape[0] < 5:
            return math.inf
        scale = float(np.abs(z).max())
        if scale == 0.0:
            return 0.0
        return float(np.abs(np.diff(z, 4, axis=0)).max()) / (384.0 * scale)

    @staticmethod
    def hermite(z: Array, h: float) -> Array:
        """Coefficients ``(m, 4, len z)`` of ``(s^3, s^2, s, 1)`` on each interval, ``s = t - t_i``.

        Slopes ``d_i = (z_{i-2} - 8 z_{i-1} + 8 z_{i+1} - z_{i+2}) / (12 h)`` (and the
        one-sided fourth-order differences at the two ends); on ``[t_i, t_i + h]`` the cubic
        with values ``z_i, z_{i+1}`` and slopes ``d_i, d_{i+1}``.
        """
        hd = np.empty_like(z)  # h times the slopes
        hd[2:-2] = z[:-4] - 8.0 * z[1:-3] + 8.0 * z[3:-1] - z[4:]
        hd[0] = -25.0 * z[0] + 48.0 * z[1] - 36.0 * z[2] + 16.0 * z[3] - 3.0 * z[4]
        hd[1] = -3.0 * z[0] - 10.0 * z[1] + 18.0 * z[2] - 6.0 * z[3] + z[4]
        hd[-2] = 3.0 * z[-1] + 10.0 * z[-2] - 18.0 * z[-3] + 6.0 * z[-4] - z[-5]
        hd[-1] = 25.0 * z[-1] - 48.0 * z[-2] + 36.0 * z[-3] - 16.0 * z[-4] + 3.0 * z[-5]
        hd /= 12.0
        dz = z[1:] - z[:-1]
        coef = np.empty((z.shape[0] - 1, 4, z.shape[1]))
        coef[:, 0] = (hd[:-1] + hd[1:] - 2.0 * dz) / h**3
        coef[:, 1] = (3.0 * dz - 2.0 * hd[:-1] - hd[1:]) / h**2
        coef[:, 2] = hd[:-1] / h
        coef[:, 3] = z[:-1]
        return coef

    def __call__(self, time: float) -> Array:
        """``A_a(time)`` (9, 9)."""
        i = min(max(int(time * self._per_second), 0), self._last)
        s = time - self._knots[i]
        z = np.array((s * s * s, s * s, s, 1.0)) @ self._coef[i]
        out: Array = (self._T @ z).reshape(9, 9)
        return out


def _lsoda(
    trajectory: Trajectory,
    weights: list[Weights],
    disturbance: ModelledDisturbance | None,
    t: Array,
    h_d: Array,
    dh_d: Array,
    rtol: float,
    atol: float,
) -> list[tuple[Array, Array]]:
    """LSODA on ``[P upper triangle (36), xi (8)]`` for each weight; one interpolant of ``A, c``.

    ``h_d``, ``dh_d`` are the reference samples on the grid ``t``.

    Returns, per weight, ``P`` upper triangles ``(N + 1, 36)`` and ``xi`` ``(N + 1, 8)``.
    """
    dynamics = AugmentedDynamics(trajectory, disturbance, t, h_d, dh_d, rtol)
    return [_lsoda_one(dynamics, w, t, rtol, atol) for w in weights]


def _lsoda_one(
    dynamics: AugmentedDynamics, weights: Weights, t: Array, rtol: float, atol: float
) -> tuple[Array, Array]:
    """Eq. (13) by LSODA (:func:`scipy.integrate.odeint`), backwards, one segment per knot.

    Between two knots of ``Q`` and ``R`` both are affine in time, so each segment is smooth;
    LSODA restarts at every knot and never steps past a segment's end (``tcrit``). Output on
    the grid points of the segment, by LSODA's interpolation; the segment's first value is
    the previous one's last, exactly.
    """
    from scipy.integrate import ODEintWarning, odeint

    n = t.size - 1
    tf = float(t[-1])
    d = weights.dim
    i0, i1, _ = packing(d)
    npk = i0.size
    knots = np.union1d(weights.q.times, weights.r.times)
    if weights.rate is not None:
        knots = np.union1d(knots, weights.rate.times)
    breaks = np.concatenate([[tf], knots[(knots > 0) & (knots < tf)][::-1], [0.0]])
    P_up = np.empty((n + 1, npk))
    xi = np.empty((n + 1, d))
    S = np.zeros((d, d))
    S[:8, :8] = weights.S
    y = np.concatenate([S[i0, i1], np.zeros(d)])
    for t0, t1 in itertools.pairwise(breaks):
        # grid points in [t1, t0] (t0 first: odeint starts at its first time), then t1 itself
        sel = np.flatnonzero((t <= t0) & (t >= t1))[::-1]
        start = 0 if sel.size and t[sel[0]] == t0 else 1
        t_out = np.concatenate([[t0][:start], t[sel]])
        if t_out[-1] != t1:
            t_out = np.append(t_out, t1)
        rhs, jac = segment_equations(dynamics, weights, float(t0), float(t1))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ODEintWarning)
            ys, info = odeint(
                rhs,
                y,
                t_out,
                Dfun=jac,
                tfirst=True,
                rtol=rtol,
                atol=atol,
                tcrit=[t1],
                mxstep=_LSODA_MAX_STEPS,
                full_output=True,
            )
        for w in caught:  # pass on whatever else was warned
            if not issubclass(w.category, ODEintWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if any(issubclass(w.category, ODEintWarning) for w in caught):
            raise RunError(
                f"solver 'lsoda' failed between t = {t1:g} and {t0:g} s: {info['message']}; "
                "try a looser rtol/atol"
            )
        P_up[sel] = ys[start : start + sel.size, :npk]
        xi[sel] = ys[start : start + sel.size, npk:]
        y = ys[-1]
    return P_up, xi


def segment_equations(
    dynamics: AugmentedDynamics, weights: Weights, t0: float, t1: float
) -> tuple[Callable[[float, Array], Array], Callable[[float, Array], Array]]:
    r"""The right-hand side of Eq. (13) on ``y`` and its Jacobian, between the knots ``t1 < t0``.

    In the augmented form of :func:`_euler` both equations are one 9x9 Riccati equation,

    .. math::

        \dot P_a = P_a M P_a - P_a A_a - A_a^T P_a - Q_a = W + W^T - Q_a, \qquad
        W = P_a (\tfrac12 M P_a - A_a),

    with ``M = [[R^{-1}, 0], [0, 0]]``, ``Q_a = [[Q, 0], [0, 0]]``: ``P`` and ``xi`` are its
    blocks. Its Jacobian is the Lyapunov operator ``dP_a -> dP_a K^T + K dP_a``,
    ``K = P_a M - A_a^T``, on the 44 unknowns, so LSODA's stiff phase never estimates it by
    differences. ``Q`` and ``R`` are affine on the segment: ``Q(t) = Q(t_0) + (t - t_0) Q'``.

    The family: the feed-forward law's ``A_a`` has ``c = 0``; the rate law's is lifted to
    ``17 x 17`` (:func:`lift_rows`), with ``M = [[0, 0, 0], [0, W^{-1}, 0], [0, 0, 0]]`` and
    ``Q_a`` of :func:`rate_q` (152 unknowns).
    """
    if weights.rate is not None:
        return _rate_segment_equations(dynamics, weights, t0, t1)
    ff = weights.feedforward
    q_0 = np.zeros((9, 9))
    q_0[:8, :8] = weights.q.at(t0)
    q_slope = np.zeros((9, 9))
    q_slope[:8, :8] = (weights.q.at(t1) - q_0[:8, :8]) / (t1 - t0)
    q_sloped = bool(np.any(q_slope))
    r_0 = weights.r.at(t0)
    r_slope = (weights.r.at(t1) - r_0) / (t1 - t0)
    m_0 = np.zeros((9, 9))
    m_0[:8, :8] = _inverse(r_0)
    r_sloped = bool(np.any(r_slope))

    def m_at(time: float) -> Array:
        if not r_sloped:
            return m_0
        m = np.zeros((9, 9))
        m[:8, :8] = _inverse(r_0 + (time - t0) * r_slope)
        return m

    half_m_0 = 0.5 * m_0

    def a_at(time: float) -> Array:
        a = dynamics(time)
        if ff:
            a[:8, 8] = 0.0
        return a

    def rhs(time: float, y: Array) -> Array:
        pa = y[_AUG_OF]
        half_m = 0.5 * m_at(time) if r_sloped else half_m_0
        w = pa @ (half_m @ pa - a_at(time))
        d = w + w.T
        d -= (q_0 + (time - t0) * q_slope) if q_sloped else q_0
        out: Array = d.ravel()[_AUG_AT]
        return out

    def jac(time: float, y: Array) -> Array:
        pa = y[_AUG_OF]
        k = pa @ m_at(time) - a_at(time).T
        # rows (i, j) of the Lyapunov operator: d(dPa)_ij / d(Pa)_kl = K_ik d_jl + d_ik K_jl
        lyap = (
            k[_AUG_ROW][:, :, None] * _EYE9[_AUG_COL][:, None, :]
            + _EYE9[_AUG_ROW][:, :, None] * k[_AUG_COL][:, None, :]
        ).reshape(44, 81)
        out: Array = lyap @ _AUG_DY
        return out

    return rhs, jac


def _rate_segment_equations(
    dynamics: AugmentedDynamics, weights: Weights, t0: float, t1: float
) -> tuple[Callable[[float, Array], Array], Callable[[float, Array], Array]]:
    """:func:`segment_equations` of the rate law: the same Riccati equation on the 17x17
    ``P_a`` of ``z = [e; u]``, ``Q_a(t)`` and ``M(t)`` evaluated at each call."""
    assert weights.rate is not None
    rate = weights.rate
    of, at, row, col, dy = _aug_tables(16)
    eye = np.eye(17)
    n_y = at.size
    ff = weights.feedforward

    # Q, R and W are affine on the segment: their values at t0 and slopes, once
    span = t1 - t0
    q_0 = np.zeros((17, 17))
    q_0[:8, :8] = weights.q.at(t0)
    q_0[8:16, 8:16] = weights.r.at(t0)
    q_slope = np.zeros((17, 17))
    q_slope[:8, :8] = (weights.q.at(t1) - q_0[:8, :8]) / span
    q_slope[8:16, 8:16] = (weights.r.at(t1) - q_0[8:16, 8:16]) / span
    q_sloped = bool(np.any(q_slope))
    w_0 = rate.at(t0)
    w_slope = (rate.at(t1) - w_0) / span
    w_sloped = bool(np.any(w_slope))
    m_0 = np.zeros((17, 17))
    m_0[8:16, 8:16] = _inverse(w_0)
    a = np.zeros((17, 17))  # A_z augmented: [[A, I, c], [0, 0, 0], [0, 0, 0]]
    a[:8, 8:16] = np.eye(8)

    def parts(time: float) -> tuple[Array, Array, Array]:
        a9 = dynamics(time)
        az = a.copy()
        az[:8, :8] = a9[:8, :8]
        az[:8, 16] = a9[:8, 8]
        qa = q_0 + (time - t0) * q_slope if q_sloped else q_0.copy()
        if ff:  # l = R c
            lin = qa[8:16, 8:16] @ a9[:8, 8]
            qa[8:16, 16] = lin
            qa[16, 8:16] = lin
        m = m_0
        if w_sloped:
            m = np.zeros((17, 17))
            m[8:16, 8:16] = _inverse(w_0 + (time - t0) * w_slope)
        return az, qa, m

    def rhs(time: float, y: Array) -> Array:
        pa = y[of]
        az, qa, m = parts(time)
        w = pa @ (0.5 * m @ pa - az)
        dd = w + w.T
        dd -= qa
        out: Array = dd.ravel()[at]
        return out

    def jac(time: float, y: Array) -> Array:
        pa = y[of]
        az, _, m = parts(time)
        k = pa @ m - az.T
        lyap = (
            k[row][:, :, None] * eye[col][:, None, :] + eye[row][:, :, None] * k[col][:, None, :]
        ).reshape(n_y, 289)
        out: Array = lyap @ dy
        return out

    return rhs, jac
