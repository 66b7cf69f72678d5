r"""Task-space control laws: DQ-LQR (Eq. (14)), proportional (K) and proportional + feed-forward.

Every controller maps the current pose ``h`` and pose Jacobian ``J`` (8 x nv) at grid step
``k`` to the joint velocity ``qdot`` and the task-space command ``u`` of the error dynamics
``de/dt = A e + u + c`` (Eq. (5)), where ``u = -N qdot`` and

    ``e = 1 - h* h_d``  (Eq. (4)),    ``N = H8-(h_d) C8 J``.

- LQR: ``u = -R^-1 (P e + xi)``, ``qdot = N^+ R^-1 (P e + xi)``      (Eq. (14))
- the feed-forward LQR: ``u = -(c + d) - R^-1 P e``; the rate-penalised LQR: the command a state,
  ``u_k = u_{k-1} + step w_k``, ``w_k = -W^-1 [0 I] (P [e_k; u_{k-1}] + xi)`` (an affine law
  with the term ``U u_{k-1}``, :class:`AffineLaw`)
- K:   ``u = -K e``,                  ``qdot = N^+ K e``
- K+FF (the paper's, ``feedforward="current"``): ``qdot = N^+ (K e - vec(h* dh_d))``;
  with ``feedforward="desired"``: ``qdot = N^+ (K e - vec(h_d* dh_d))`` (the term then cancels
  ``c`` exactly). Both coincide on the trajectory.

Each law is written once, as plain data: an :class:`AffineLaw` ``-u = G e + F h + f`` over a
chunk of steps, which the closed loop (:mod:`dqlqr.loop`) combines for any number of runs,
and :meth:`Controller.command` evaluates at one step for a real-time loop. ``vec(h* h_d) =
H8-(h_d) C8 vec h`` (:func:`dqlqr.dualquat.hminus_c8`), so one matrix gives both the error and
``N``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.control.pinv import Pseudoinverse
from dqlqr.dualquat import HMC, ONE, hminus_c8
from dqlqr.errors import InputError, ScheduleError

if TYPE_CHECKING:
    from dqlqr.planner import Schedule
    from dqlqr.planner.spline import ScheduleSpline

Array = NDArray[np.float64]

_EYE8 = np.eye(8)
_EYE8.setflags(write=False)
_ZERO8 = np.zeros(8)
_ZERO8.setflags(write=False)
_F8 = np.dtype(np.float64)


def _floats(x: ArrayLike) -> Array:
    """``x`` as a float array (itself when it is one already: the common case, made cheap)."""
    if x.__class__ is np.ndarray and x.dtype == _F8:
        return x
    return np.asarray(x, dtype=np.float64)


class Command(NamedTuple):
    """One control step's output: joint velocity, task-space command and diagnostics.

    A named tuple (immutable, and cheaper to make than a frozen dataclass: it is made once per
    control step).
    """

    qdot: Array
    u: Array
    e: Array
    sigma_min: float


class AffineLaw(NamedTuple):
    """A control law over a chunk of ``c`` steps as plain data:
    ``-u_k = G_k e_k + F_k h_k + U_k u_{k-1} + f_k``.

    ``G`` (c, 8, 8) feeds back the error, ``F`` (c, 8, 8) the pose (``None`` when zero), ``U``
    (c, 8, 8) the previous command ``u_{k-1}`` (``None`` when zero: a law without state; the
    rate law's, whose command is a state, has one) and ``f`` (c, 8) is the feed-forward; ``G``
    may be one (8, 8) and ``f`` one (8,) for every step. The closed loop combines these for any
    number of runs at once, ``u_{k-1}`` its own record of each run's last command (``u_{-1}``:
    the command before the run, zero from rest).
    """

    G: Array
    F: Array | None
    f: Array
    U: Array | None = None


class Controller:
    """A task-space controller: a law ``u = -(G e + F h + f)`` or any ``u(e, h, h_d, dh_d)``.

    Subclasses implement :meth:`law` (an affine law as plain data: the closed loop then runs any
    number of them at once) or, for a law that is not affine, :meth:`task_command` (called once
    per step and run).
    """

    kind: str = "controller"

    def __init__(self, pinv: Pseudoinverse | None = None) -> None:
        if pinv is not None and not isinstance(pinv, Pseudoinverse):
            raise InputError.about(
                "pinv",
                f"expected a dqlqr.control.Pseudoinverse (or None), got {type(pinv).__name__}",
            )
        self.pinv = pinv if pinv is not None else Pseudoinverse()

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw | None:
        """The law over the grid steps ``steps`` (``c`` of them) as an :class:`AffineLaw`, given
        the reference ``h_d``, ``dh_d`` (c, 8) on them; ``None`` (the default) when the law is not
        affine, and :meth:`task_command` gives ``u`` step by step."""
        return None

    def task_command(self, k: int, e: Array, h: Array, h_d: Array, dh_d: Array) -> Array:
        """The task-space command ``u`` (8,) at grid step ``k`` for the error ``e``.

        By default from :meth:`law` at that one step: ``u = -(G e + F h + f)``.
        """
        law = self.law(slice(k, k + 1), h_d[None], dh_d[None])
        if law is None:
            raise NotImplementedError(
                f"{type(self).__name__}: implement law() (an affine law) or task_command()"
            )
        G, f = law.G, law.f
        b = (G if G.ndim == 2 else G[0]) @ e + (f if f.ndim == 1 else f[0])
        if law.F is not None:
            b += law.F[0] @ h
        return -b

    def describe(self) -> dict[str, Any]:
        """JSON-able description for metadata."""
        return {"kind": self.kind, "threshold": self.pinv.threshold, "damping": self.pinv.damping}

    def check_grid(self, n_steps: int, step: float) -> None:
        """Raise if the controller cannot run on the grid ``t_k = k step``, ``k = 0..n_steps``.

        Stateless controllers run on any grid; the LQR controller checks its schedule's.
        """

    def command(
        self, k: int, h: ArrayLike, J: ArrayLike, h_d: ArrayLike, dh_d: ArrayLike
    ) -> Command:
        """One control step, as a robot's real-time loop calls it: ``qdot = -N^+ u`` with
        ``N = H8-(h_d) C8 J`` and ``u`` from the law (:meth:`task_command`)."""
        if not (
            h.__class__ is J.__class__ is h_d.__class__ is dh_d.__class__ is np.ndarray
            and h.dtype == J.dtype == h_d.dtype == dh_d.dtype == _F8
        ):  # the common case in one test
            h, J, h_d, dh_d = _floats(h), _floats(J), _floats(h_d), _floats(dh_d)
        hc = hminus_c8(h_d)
        e = ONE - hc.dot(h)  # Eq. (4): e = 1 - h* h_d
        u = self.task_command(k, e, h, h_d, dh_d)
        qdot, s_min = self.pinv.solve(hc.dot(J), -u)
        return Command(qdot, u, e, s_min)

    def law_at(self, t: float, h_d: Array, dh_d: Array) -> tuple[Array, Array]:
        """The law at the time ``t`` (s) for the reference ``h_d``, ``dh_d`` (8,) there, as
        ``([G F] (8, 8) or (8, 16), f (8,))``: ``-u = G e + F h + f``. What a loop on its own
        clock asks (:mod:`dqlqr.live`); by default :meth:`law` at one step (a law that does not
        depend on the step, as K and K+FF).

        Raises
        ------
        InputError
            If the controller has no affine law (:meth:`task_command` only).
        """
        law = self.law(slice(0, 1), h_d[None], dh_d[None])
        if law is None:
            raise InputError(
                f"{type(self).__name__}: has no affine law (law()), which a loop on a clock needs"
            )
        G = law.G if law.G.ndim == 2 else law.G[0]
        f = law.f if law.f.ndim == 1 else law.f[0]
        if law.F is not None:
            G = np.concatenate((G, law.F[0] if law.F.ndim == 3 else law.F), axis=1)
        return G, f

    def command_at(
        self, t: float, h: ArrayLike, J: ArrayLike, h_d: ArrayLike, dh_d: ArrayLike
    ) -> Command:
        """:meth:`command` at the time ``t`` (s) instead of a grid step: the law of
        :meth:`law_at`, ``qdot = N^+ (G e + F h + f)``."""
        h, J, h_d, dh_d = _floats(h), _floats(J), _floats(h_d), _floats(dh_d)
        hc = hminus_c8(h_d)
        e = ONE - hc.dot(h)  # Eq. (4): e = 1 - h* h_d
        GF, f = self.law_at(t, h_d, dh_d)
        if GF.shape[1] == 24:  # a law with state (the rate law): its last command
            last = getattr(self, "last_u", None)
            up = np.zeros(8) if last is None else last
            b = GF.dot(np.concatenate((e, h, up))) + f
            self.last_u = -b
        else:
            b = GF.dot(np.concatenate((e, h)) if GF.shape[1] == 16 else e) + f
        qdot, s_min = self.pinv.solve(hc.dot(J), b)
        return Command(qdot, -b, e, s_min)

    def step(self, robot: Any, k: int, q: ArrayLike, h_d: ArrayLike, dh_d: ArrayLike) -> Command:
        """Convenience for a real robot loop: pose and Jacobian from ``robot`` at ``q``."""
        h, J = robot.pose_and_jacobian(q)
        return self.command(k, h, J, h_d, dh_d)


class ProportionalController(Controller):
    """The K controller: ``u = -K e``, ``qdot = N^+ K e``, with ``K = k I8``."""

    kind = "k"

    def __init__(self, k: float = 10.0, pinv: Pseudoinverse | None = None) -> None:
        super().__init__(pinv)
        if not (np.isfinite(k) and k > 0):
            raise InputError.about("k", f"expected a finite gain > 0, got {k!r}")
        self.k = float(k)

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        return AffineLaw(self.k * _EYE8, None, _ZERO8)

    def check_grid(self, n_steps: int, step: float) -> None:
        """Raise :class:`~dqlqr.errors.RunError` if ``step * k >= 2`` (the loop would diverge)."""
        from dqlqr.planner.stiffness import check_closed_loop

        check_closed_loop(self.k, step, "k")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "k": self.k}


class FeedforwardController(ProportionalController):
    """The K+FF controller: ``u = -(K e - vec(x* dh_d))``, ``x = h`` (paper) or ``x = h_d``."""

    kind = "kff"

    def __init__(
        self, k: float = 10.0, feedforward: str = "current", pinv: Pseudoinverse | None = None
    ) -> None:
        super().__init__(k, pinv)
        if feedforward not in ("current", "desired"):
            raise InputError.about(
                "feedforward", f"expected 'current' (the paper's) or 'desired', got {feedforward!r}"
            )
        self.feedforward = feedforward

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        # -u = K e - vec(x* dh_d) = K e - H8-(dh_d) C8 x, with x = h or h_d
        c = h_d.shape[0]
        G = self.k * _EYE8
        hf = (dh_d @ HMC).reshape(c, 8, 8)
        if self.feedforward == "current":
            return AffineLaw(G, -hf, _ZERO8)
        return AffineLaw(G, None, -(hf @ h_d[..., None])[..., 0])

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "feedforward": self.feedforward}


class LQRController(Controller):
    """DQ-LQR from a schedule: ``u_k = -R_k^-1 (P_k e + xi_k)`` (Eqs. (8), (10), (14)).

    On the schedule's own grid the loop plays its knots exactly. With a ``spline``
    (:class:`dqlqr.planner.spline.ScheduleSpline` of this schedule) it also answers at any time
    of the horizon: :meth:`law_at`, and a run on another grid of the same horizon (a 10 ms plan
    played at 1 ms).
    """

    kind = "lqr"

    def __init__(
        self,
        schedule: Schedule,
        pinv: Pseudoinverse | None = None,
        spline: ScheduleSpline | None = None,
    ) -> None:
        """A rate-law schedule (:attr:`dqlqr.planner.Schedule.rate`) plays on its own grid
        only, and :meth:`command` (one run's real-time call) then keeps the last command
        itself (:attr:`last_u`, zero at first; set it to the arm's before a run)."""
        from dqlqr.planner import Schedule

        if not isinstance(schedule, Schedule):
            raise InputError.about(
                "schedule",
                "expected a dqlqr.planner.Schedule (from dqlqr.plan or Schedule.load), got "
                f"{type(schedule).__name__}",
            )
        super().__init__(pinv)
        self.schedule = schedule
        self.spline = spline
        self._play_step: float | None = None  # the run's step, when not the schedule's
        #: The rate law's last command ``u_{k-1}`` for :meth:`command` (8,).
        self.last_u = np.zeros(8)

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        s = self.schedule
        if s.rate:
            G, U, f = s.rate_law(steps, s.step)
            return AffineLaw(G, None, f, U)
        if self._play_step is not None:
            assert self.spline is not None  # check_grid
            start = steps.start or 0
            G, f = self.spline.law_at((start + np.arange(h_d.shape[0])) * self._play_step)
            return AffineLaw(G, None, f)
        return AffineLaw(s.gains(steps), None, s.feedforward[steps])

    def law_at(self, t: float, h_d: Array, dh_d: Array) -> tuple[Array, Array]:
        """``(R^-1 P(t), R^-1 xi(t))`` from the spline (module :mod:`dqlqr.planner.spline`).

        The rate law's: ``([G 0 U] (8, 24), f)``, :meth:`dqlqr.planner.Schedule.rate_law` at
        the schedule's step, linear in ``t`` between the two grid points around it (exact at
        them), so that ``-u = G e + U u_prev + f``.

        Raises
        ------
        ScheduleError
            Without a spline (the paper's and the feed-forward law).
        """
        s = self.schedule
        if s.rate:
            x = min(max(t, 0.0), s.horizon) / s.step
            k = min(int(x), s.n_steps - 1)
            a = min(max(x - k, 0.0), 1.0)
            G, U, f = s.rate_law(slice(k, k + 2), s.step)
            if a == 0.0:
                G, U, f = G[:1], U[:1], f[:1]
            else:
                G, U, f = ((1.0 - a) * m[:1] + a * m[1:] for m in (G, U, f))
            return np.concatenate((G[0], np.zeros((8, 8)), U[0]), axis=1), f[0]
        if self.spline is None:
            raise ScheduleError(
                "this LQR controller has no ScheduleSpline, so it answers only on its "
                "schedule's grid; make it with Scenario.controller() or pass spline="
            )
        return self.spline.law_at_one(t)

    def task_command(self, k: int, e: Array, h: Array, h_d: Array, dh_d: Array) -> Array:
        """The law at one step, from the schedule's gains cached a chunk at a time
        (:meth:`dqlqr.planner.Schedule.command`): what a real-time loop calls."""
        if not self.schedule.rate:
            return self.schedule.command(k, e)
        u = self.schedule.command(k, e, self.last_u)
        self.last_u = u
        return u

    def check_grid(self, n_steps: int, step: float) -> None:
        """Raise unless the run's grid is the schedule's, or (with a spline) another grid of
        its horizon; then check the closed loop's stability at the run's step."""
        s = self.schedule
        self._play_step = None
        same = s.n_steps == n_steps and abs(s.step - step) <= 1e-12 * max(1.0, step)
        if s.rate:
            if not same:
                raise ScheduleError(
                    f"a rate-penalised schedule ({s.n_steps} steps of {s.step:g} s) plays on its "
                    f"own grid only, not on {n_steps} steps of {step:g} s (its law's command "
                    "moves by step * w a step); plan it again on the run's grid"
                )
            from dqlqr.planner.stiffness import (
                CLOSED_LOOP_LIMIT,
                check_closed_loop,
                max_rate_gain,
            )

            gain, where = max_rate_gain(s, at_least=CLOSED_LOOP_LIMIT / step)
            check_closed_loop(gain, step, f"lambda_max(W^-1 P_uu) at t = {where:g} s")
            return
        if not same:
            if self.spline is None or abs(n_steps * step - s.horizon) > 1e-9 * max(1.0, s.horizon):
                raise ScheduleError(
                    f"schedule grid ({s.n_steps} steps of {s.step:g} s, horizon {s.horizon:g} s)"
                    f" does not match the simulation ({n_steps} steps of {step:g} s, horizon "
                    f"{n_steps * step:g} s); plan again with the same horizon and step"
                    + ("" if self.spline is None else " (or the same horizon)")
                )
            self._play_step = float(step)
        from dqlqr.planner.stiffness import CLOSED_LOOP_LIMIT, check_closed_loop, max_feedback_gain

        gain, where = max_feedback_gain(s, at_least=CLOSED_LOOP_LIMIT / step)
        check_closed_loop(gain, step, f"lambda_max(R^-1 P) at t = {where:g} s")

    def describe(self) -> dict[str, Any]:
        meta = self.schedule.meta
        out = {**super().describe(), "weights": meta.get("weights"), "solver": meta.get("solver")}
        if self._play_step is not None and self.spline is not None:
            out["schedule_step"] = self.schedule.step
            out["interpolation"] = self.spline.describe()["interpolation"]
        return out
