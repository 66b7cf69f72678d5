r"""Receding-horizon DQ-LQR: Eq. (13) replanned over a window that moves with time.

Every ``replan`` seconds, at ``t_j = j R``, the Riccati and feed-forward equations are solved
backwards over the window ``[t_j, min(t_j + W, t_f)]`` from the terminal weight,
``P(t_j + W) = S``, ``xi(t_j + W) = 0`` (:func:`dqlqr.planner.solvers.plan_window`), and that
schedule is played until the next replan:

.. math::

    u(t) = -R^{-1}(t) \bigl(P_j(t) e + \xi_j(t)\bigr), \qquad t_j \le t < t_{j+1}.

So the reference need only be known ``W`` ahead. A window never reaches past the scenario's
horizon ``t_f``: with ``W >= t_f`` every replan solves the tail of the full-horizon problem
and the run is the full-horizon LQR's (to rounding, 1e-9). A shorter window is a weaker
controller early on when ``S`` is small (the paper's ``S = 0``: the gains of a short window
have not grown to their steady value), the trade-off ``docs/howto/receding-horizon.md``
measures. :class:`RecedingLQRController` plays it in the offline loop (on the plan's grid, the
window's knots exactly) and in the live loop (at any time, the window's
:class:`~dqlqr.planner.spline.ScheduleSpline`).
"""

from __future__ import annotations

import math
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.control import AffineLaw, Controller, Pseudoinverse
from dqlqr.errors import InputError, ScheduleError
from dqlqr.planner.dynamics import ModelledDisturbance
from dqlqr.planner.schedule import Schedule
from dqlqr.planner.solvers import WindowTerms, plan_window
from dqlqr.planner.spline import ScheduleSpline
from dqlqr.planner.stiffness import check_step
from dqlqr.streaming import StreamingReference
from dqlqr.trajectory import Trajectory
from dqlqr.weights import Weights

Array = NDArray[np.float64]


def _steps(value: float, step: float, name: str) -> int:
    """``value / step`` as a whole number >= 1, or ``name: ...``."""
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError.about(name, f"expected seconds > 0, got {value!r}")
    n = round(value / step)
    if n < 1 or abs(n * step - value) > 1e-9 * max(1.0, value):
        raise InputError.about(
            name,
            f"{value:g} s is not a whole number of steps of {step:g} s "
            f"(expected a multiple of the step)",
        )
    return n


class RecedingHorizon:
    """The windows of a receding-horizon plan (module docstring), planned when first asked.

    Parameters
    ----------
    trajectory, weights, disturbance
        What each window is planned for (the reference is sampled only inside the window).
    window, replan
        ``W`` and ``R`` in seconds, whole multiples of ``step``.
    step, horizon
        The plan's grid step and the scenario's horizon ``t_f``.
    solver
        ``"euler"`` or ``"rk4"``.

    Attributes
    ----------
    replans
        How many windows were planned.
    terms
        The euler data the windows share (:class:`~dqlqr.planner.solvers.WindowTerms`), or
        None (``"rk4"``, a :class:`~dqlqr.streaming.StreamingReference`, or a reference that
        ends before the horizon: each window samples its own).
    """

    def __init__(
        self,
        trajectory: Trajectory,
        weights: Weights,
        *,
        window: float,
        replan: float,
        step: float,
        horizon: float,
        solver: str = "euler",
        disturbance: ModelledDisturbance | None = None,
    ) -> None:
        self.trajectory, self.weights, self.disturbance = trajectory, weights, disturbance
        self.step, self.horizon, self.solver = float(step), float(horizon), solver
        self.n_window = _steps(window, step, "window")
        self.n_replan = _steps(replan, step, "replan")
        self.n_horizon = round(horizon / step)
        self.window, self.replan = float(window), float(replan)
        if self.n_replan > self.n_window:
            raise InputError.about(
                "replan",
                f"{replan:g} s is longer than the window {window:g} s (a window must last "
                "until the next replan); expected replan <= window",
            )
        if solver not in ("euler", "rk4"):
            raise InputError.about(
                "solver",
                f"a receding-horizon plan uses 'euler' or 'rk4', got {solver!r}",
            )
        check_step(solver, weights, float(horizon), float(step))
        self.replans = 0
        self._cache: dict[int, tuple[Schedule, ScheduleSpline | None]] = {}
        self._lock = threading.Lock()
        self._pending: dict[int, Future[tuple[Schedule, ScheduleSpline | None]]] = {}
        self._pool: ThreadPoolExecutor | None = None
        self.last = (self.n_horizon - 1) // self.n_replan
        # the euler data of the grid points, shared by the overlapping windows (not for a
        # stream, whose samples move as more arrive; nor for a reference that ends before
        # the horizon, whose windows fail where they reach past its end)
        self.terms: WindowTerms | None = None
        covers = trajectory.duration is None or self.horizon <= trajectory.duration * (1 + 1e-9)
        if solver == "euler" and covers and not isinstance(trajectory, StreamingReference):
            self.terms = WindowTerms(trajectory, weights, self.step, self.n_horizon, disturbance)

    def index(self, t: float) -> int:
        """The replan ``j`` whose window plays at time ``t``: ``floor(t / R)``."""
        j = math.floor(t / self.replan + 1e-9)
        return min(max(j, 0), self.last)

    def plan(self, j: int) -> Schedule:
        """Window ``j``: Eq. (13) over ``[j R, min(j R + W, t_f)]`` (grid steps, exactly); with
        euler from the data the windows share (:class:`~dqlqr.planner.solvers.WindowTerms`)."""
        first = j * self.n_replan
        last = min(first + self.n_window, self.n_horizon)
        self.replans += 1
        if self.terms is not None:
            return self.terms.plan(first, last)
        return plan_window(
            self.trajectory,
            self.weights,
            first * self.step,
            last * self.step,
            self.step,
            self.solver,
            self.disturbance,
        )

    def _keep(self, j: int, hit: tuple[Schedule, ScheduleSpline | None]) -> None:
        with self._lock:
            self._cache[j] = hit
            for old in [k for k in self._cache if k < j - 1]:
                del self._cache[old]

    def window_of(self, j: int) -> Schedule:
        """Window ``j``'s schedule, planned on first use (the last two are kept)."""
        hit = self._cache.get(j)
        if hit is None:
            hit = self._waited(j) or (self.plan(j), None)
            self._keep(j, hit)
        return hit[0]

    def _spline(self, j: int, schedule: Schedule) -> ScheduleSpline:
        spline = ScheduleSpline(
            schedule,
            self.trajectory,
            self.weights,
            self.disturbance,
            offset=j * self.n_replan * self.step,
        )
        spline.law_at_one(j * self.n_replan * self.step)  # its slopes, now
        return spline

    def spline_of(self, j: int) -> ScheduleSpline:
        """Window ``j`` at any time (its :class:`ScheduleSpline`, on the loop's clock)."""
        hit = self._cache.get(j)
        if hit is None or hit[1] is None:
            got = hit or self._waited(j)
            schedule = got[0] if got is not None else self.plan(j)
            spline = got[1] if got is not None else None
            hit = (schedule, spline if spline is not None else self._spline(j, schedule))
            self._keep(j, hit)
        assert hit[1] is not None
        return hit[1]

    def prefetch(self, j: int) -> None:
        """Plan window ``j`` (and its spline's slopes) on a worker thread, unless it is planned
        or under way: a live loop asks for the next window while it plays this one, so that
        the replan runs in the periods' idle time instead of inside the cycle that needs it."""
        if j > self.last or j in self._cache or j in self._pending:
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="dqlqr-replan")

        def build() -> tuple[Schedule, ScheduleSpline | None]:
            schedule = self.plan(j)
            return schedule, self._spline(j, schedule)

        self._pending[j] = self._pool.submit(build)

    def _waited(self, j: int) -> tuple[Schedule, ScheduleSpline | None] | None:
        """A prefetched window ``j``, waited for; None if none was asked for."""
        future = self._pending.pop(j, None)
        return None if future is None else future.result()

    def describe(self) -> dict[str, Any]:
        return {
            "window": self.window,
            "replan": self.replan,
            "solver": self.solver,
            "weights": self.weights.describe(),
        }


class RecedingLQRController(Controller):
    """DQ-LQR replanned over a moving window (:class:`RecedingHorizon`).

    In the offline loop on the plan's grid, step ``k`` plays window ``j = floor(k tau / R)`` at
    its knot ``k - j R / tau`` exactly; on another grid, and in the live loop, the window's
    spline at the time.
    """

    kind = "lqr"

    def __init__(self, receding: RecedingHorizon, pinv: Pseudoinverse | None = None) -> None:
        super().__init__(pinv)
        self.receding = receding
        self._play_step = receding.step

    def check_grid(self, n_steps: int, step: float) -> None:
        r = self.receding
        if abs(n_steps * step - r.horizon) > 1e-9 * max(1.0, r.horizon):
            raise InputError.about(
                "horizon",
                f"the receding-horizon plan is for {r.horizon:g} s, the run is "
                f"{n_steps * step:g} s",
            )
        self._play_step = float(step)

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        r = self.receding
        start = steps.start or 0
        c = h_d.shape[0]
        k = start + np.arange(c)
        G = np.empty((c, 8, 8))
        f = np.empty((c, 8))
        on_grid = abs(self._play_step - r.step) <= 1e-12 * r.step
        if r.weights.rate is not None:  # the rate law: its windows on their grid, G U f
            if not on_grid:
                raise ScheduleError(
                    "a receding-horizon rate-penalised law plays on its plan's grid only "
                    f"({r.step:g} s), not at {self._play_step:g} s"
                )
            U = np.empty((c, 8, 8))
            j = np.minimum(k // r.n_replan, r.last)
            for jj in np.unique(j):
                rows = np.flatnonzero(j == jj)
                local = k[rows] - int(jj) * r.n_replan
                G[rows], U[rows], f[rows] = r.window_of(int(jj)).rate_law(local, r.step)
            return AffineLaw(G, None, f, U)
        if on_grid:
            j = np.minimum(k // r.n_replan, r.last)
            for jj in np.unique(j):
                rows = np.flatnonzero(j == jj)
                local = k[rows] - int(jj) * r.n_replan
                schedule = r.window_of(int(jj))
                G[rows] = schedule.gains(local)
                f[rows] = schedule.feedforward[local]
            return AffineLaw(G, None, f)
        t = k * self._play_step
        for i, ti in enumerate(t):
            G[i], f[i] = self.law_at(float(ti), h_d[i], dh_d[i])
        return AffineLaw(G, None, f)

    def law_at(self, t: float, h_d: Array, dh_d: Array) -> tuple[Array, Array]:
        """The law of the window playing at ``t``, between its knots by its spline; the next
        window is planned meanwhile on a worker thread (:meth:`RecedingHorizon.prefetch`)."""
        r = self.receding
        if r.weights.rate is not None:
            raise ScheduleError(
                "a receding-horizon rate-penalised law plays on its plan's grid only (not on a "
                "clock: the live loop)"
            )
        j = r.index(t)
        spline = r.spline_of(j)
        r.prefetch(j + 1)
        return spline.law_at_one(t)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), **self.receding.describe(), "replans": self.receding.replans}
