r"""Task-space controllers: DQ-LQR (Eq. (14)), proportional (K) and proportional + feed-forward.

Every controller maps the current pose ``h`` and pose Jacobian ``J`` (8 x nv) at grid step
``k`` to the joint velocity ``qdot`` and the task-space command ``u`` of the error dynamics
``de/dt = A e + u + c`` (Eq. (5)), where ``u = -N qdot`` and

    ``e = 1 - h* h_d``  (Eq. (4)),    ``N = H8-(h_d) C8 J``.

- LQR: ``u = -R^-1 (P e + xi)``, ``qdot = N^+ R^-1 (P e + xi)``      (Eq. (14))
- K:   ``u = -K e``,                  ``qdot = N^+ K e``
- K+FF (the paper's, ``feedforward="current"``): ``qdot = N^+ (K e - vec(h* dh_d))``;
  with ``feedforward="desired"``: ``qdot = N^+ (K e - vec(h_d* dh_d))`` (the term then cancels
  ``c`` exactly). Both coincide on the trajectory.

``N^+`` is the SVD pseudo-inverse. Near a singularity, damped least squares switch on
smoothly: with the smallest singular value ``s_min`` below ``threshold``,
``lambda^2 = (1 - (s_min/threshold)^2) damping^2`` and ``N^+ = V diag(s / (s^2 + lambda^2)) U^T``
(Nakamura & Hanafusa's singularity-robust inverse). Far from singularities it is the exact
pseudo-inverse, so the paper's numbers are unchanged.

**Speed** (#6). A control step must fit a robot's control period, so the arithmetic avoids
numpy's per-call overhead where it can: ``vec(h* h_d) = H8-(h_d) C8 vec h``, so one matrix
``H8-(h_d) C8`` (built by one product with a constant) gives both the error and ``N``; and
far from singular (``s_min`` above the threshold, ``cond(N) <= 100``) the pseudo-inverse of a
full-column-rank ``N`` is ``(N^T N)^-1 N^T``, solved by Cholesky, with ``s_min`` from the
eigenvalues of ``N^T N`` (both within ``cond(N)^2 eps = 1e-12`` of the SVD's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError, ScheduleError

if TYPE_CHECKING:
    from dqlqr.lqr import Schedule

Array = NDArray[np.float64]

#: The largest rank of ``N`` (and of the pose Jacobian): unit dual quaternions form a
#: 6-dimensional space, so a 7-joint arm's ``N`` has a 7th singular value that is always zero.
TASK_RANK = 6

_C8 = np.diag(dq.C8).copy()
#: ``H8-(x) C8`` is linear in ``x``: ``(x @ HMC).reshape(8, 8)``; entries 0 and +-1, so exact.
HMC = np.stack([(dq.hminus(np.eye(8)[j]) * _C8).ravel() for j in range(8)])
HMC.setflags(write=False)
#: The unit dual quaternion ``1``.
ONE = dq.ONE
_EYE8 = np.eye(8)
_EYE8.setflags(write=False)
#: ``cond(N)^2`` up to which the normal equations replace the SVD (error ``<= 1e4 eps``).
_NORMAL_COND2 = 1e4


def hminus_c8(x: Array) -> Array:
    """``H8-(x) C8`` (8, 8) of one dual quaternion ``x`` (8,): ``vec(y* x) = H8-(x) C8 vec y``."""
    return (x @ HMC).reshape(8, 8)


def _floats(x: ArrayLike) -> Array:
    """``x`` as a float array (itself when it is one already: the common case, made cheap)."""
    if x.__class__ is np.ndarray and x.dtype == _F8:
        return x
    return np.asarray(x, dtype=np.float64)


_F8 = np.dtype(np.float64)


def _lapack() -> Any:
    global _LAPACK
    if _LAPACK is None:
        from scipy.linalg import lapack

        _LAPACK = lapack
    return _LAPACK


_LAPACK: Any = None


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
    """A control law over a chunk of ``c`` steps as plain data: ``-u_k = G_k e_k + F_k h_k + f_k``.

    ``G`` (c, 8, 8) feeds back the error, ``F`` (c, 8, 8) the pose (``None`` when zero) and ``f``
    (c, 8) is the feed-forward. The closed loop combines these for any number of runs at once.
    """

    G: Array
    F: Array | None
    f: Array


@dataclass(frozen=True)
class Pseudoinverse:
    """The SVD pseudo-inverse with damping that switches on near singularity.

    Parameters
    ----------
    threshold
        Smallest singular value of ``N`` below which damping starts (``0`` never damps).
        For an arm with more than 6 joints that is the 6th: ``N`` then has rank <= 6 by
        construction (the poses form a 6-dimensional space), and the rest is its null space.
    damping
        The damping factor ``lambda`` reached at an exact singularity.
    """

    threshold: float = 1e-2
    damping: float = 1e-2

    def __post_init__(self) -> None:
        for name in ("threshold", "damping"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name}: expected a finite number >= 0, got {v!r}")

    def solve(self, N: Array, b: Array) -> tuple[Array, float]:
        """``(N^+ b, s_min)``: the (damped) least-squares joint velocity and ``N``'s s_min.

        Far from singular (``s_min >= 1.01 threshold`` and ``cond(N) <= 100``) by the normal
        equations (module docstring), else by the SVD; the two agree to ``1e-12``.
        """
        x, s_min = self._batch.solve(N[None], b[None])
        return x[0], float(s_min[0])

    def solve_svd(self, N: Array, b: Array) -> tuple[Array, float]:
        """:meth:`solve` always by the SVD: ``N^+ = V diag(inv(s)) U^T``."""
        x, s_min = _solve_svd(
            N[None], b[None], np.array([self.threshold]), np.array([self.damping])
        )
        return x[0], float(s_min[0])

    @cached_property
    def _batch(self) -> BatchPseudoinverse:
        return BatchPseudoinverse([self])


#: Batches up to this size go row by row through LAPACK (numpy's batched calls cost more there).
_SMALL_BATCH = 4


class BatchPseudoinverse:
    """:meth:`Pseudoinverse.solve` for ``m`` systems at once, one pseudo-inverse each.

    A pseudo-inverse class of the user's (a subclass overriding ``solve``) is called row by row.
    """

    def __init__(self, pinvs: Sequence[Pseudoinverse]) -> None:
        own = np.array([type(p) is Pseudoinverse for p in pinvs], dtype=bool)
        self.pinvs = list(pinvs)
        self.all_own = bool(own.all())
        self.own = np.flatnonzero(own)
        self.foreign = np.flatnonzero(~own)
        self.threshold = np.array([p.threshold for p in pinvs])
        self.damping = np.array([p.damping for p in pinvs])
        self.min2 = (1.01 * self.threshold) ** 2

    def solve(self, N: Array, b: Array) -> tuple[Array, Array]:
        """``(x (m, nv), s_min (m,))`` for ``N (m, 8, nv)``, ``b (m, 8)``."""
        if self.all_own:
            return self._solve(N, b, slice(None))
        m, _, nv = N.shape
        x, s_min = np.empty((m, nv)), np.empty(m)
        own = self.own
        if own.size:
            x[own], s_min[own] = self._solve(N[own], b[own], own)
        for i in self.foreign:
            x[i], s_min[i] = self.pinvs[i].solve(N[i], b[i])
        return x, s_min

    def _solve(self, N: Array, b: Array, rows: Any) -> tuple[Array, Array]:
        thr, min2 = self.threshold[rows], self.min2[rows]
        m, _, nv = N.shape
        if nv > TASK_RANK:  # redundant: N^T N is singular by construction
            return _solve_svd(N, b, thr, self.damping[rows])
        Nt = N.transpose(0, 2, 1)
        G = Nt @ N
        rhs = Nt @ b[..., None]
        if m <= _SMALL_BATCH:
            x, s_min = np.empty((m, nv)), np.empty(m)
            ok = np.zeros(m, dtype=bool)
            lapack = _lapack()
            for i in range(m):
                eig = lapack.dsyevd(G[i], compute_v=0)[0]
                low = float(eig[0])
                if low >= min2[i] and low * _NORMAL_COND2 >= eig[-1]:
                    _, xi, info = lapack.dposv(G[i], rhs[i], overwrite_a=1, overwrite_b=1)
                    if info == 0:
                        x[i], s_min[i], ok[i] = xi[:, 0], math.sqrt(low), True
            if ok.all():
                return x, s_min
        else:
            w = np.linalg.eigvalsh(G)
            lo = w[:, 0]
            ok = (lo >= min2) & (lo * _NORMAL_COND2 >= w[:, -1])
            if ok.all():
                return np.asarray(np.linalg.solve(G, rhs)[..., 0]), np.sqrt(lo)
            x, s_min = np.empty((m, nv)), np.empty(m)
            x[ok] = np.linalg.solve(G[ok], rhs[ok])[..., 0]
            s_min[ok] = np.sqrt(lo[ok])
        bad = ~ok
        x[bad], s_min[bad] = _solve_svd(N[bad], b[bad], thr[bad], self.damping[rows][bad])
        return x, s_min


def _solve_svd(N: Array, b: Array, thr: Array, damp: Array) -> tuple[Array, Array]:
    """``N^+ b`` by the SVD for ``m`` systems, damped below ``thr`` (module docstring)."""
    U, s, Vt = np.linalg.svd(N, full_matrices=False)
    if s.shape[1] > TASK_RANK:  # beyond the 6th, zero by construction: the null space
        U, s, Vt = U[..., :TASK_RANK], s[:, :TASK_RANK], Vt[:, :TASK_RANK]
    s_min = s[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        damped = s_min < thr
        lam2 = np.where(damped, (1.0 - (s_min / np.where(thr > 0, thr, 1.0)) ** 2) * damp**2, 0.0)
        plain = np.where(s > 1e-12 * s[:, :1], 1.0 / np.where(s > 0, s, 1.0), 0.0)
        inv = np.where(damped[:, None], s / (s * s + lam2[:, None]), plain)
    x = Vt.transpose(0, 2, 1) @ (inv * (U.transpose(0, 2, 1) @ b[..., None])[..., 0])[..., None]
    return x[..., 0], s_min


class Controller:
    """A task-space controller: a law ``u = -(G e + F h + f)`` or any ``u(e, h, h_d, dh_d)``.

    Subclasses implement :meth:`law` (an affine law as plain data: the closed loop then runs any
    number of them at once) or, for a law that is not affine, :meth:`task_command` (called once
    per step and run).
    """

    kind: str = "controller"

    def __init__(self, pinv: Pseudoinverse | None = None) -> None:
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
        b = law.G[0] @ e + law.f[0]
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
        h, J, h_d, dh_d = _floats(h), _floats(J), _floats(h_d), _floats(dh_d)
        hc = hminus_c8(h_d)
        e = ONE - hc @ h  # Eq. (4): e = 1 - h* h_d
        u = self.task_command(k, e, h, h_d, dh_d)
        qdot, s_min = self.pinv.solve(hc @ J, -u)
        return Command(qdot, u, e, s_min)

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
            raise InputError(f"k: expected a finite gain > 0, got {k!r}")
        self.k = float(k)

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        c = h_d.shape[0]
        return AffineLaw(np.broadcast_to(self.k * _EYE8, (c, 8, 8)), None, np.zeros((c, 8)))

    def check_grid(self, n_steps: int, step: float) -> None:
        """Raise :class:`~dqlqr.errors.RunError` if ``step * k >= 2`` (the loop would diverge)."""
        from dqlqr.stiffness import check_closed_loop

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
            raise InputError(
                f"feedforward: expected 'current' (the paper's) or 'desired', got {feedforward!r}"
            )
        self.feedforward = feedforward

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        # -u = K e - vec(x* dh_d) = K e - H8-(dh_d) C8 x, with x = h or h_d
        c = h_d.shape[0]
        G = np.broadcast_to(self.k * _EYE8, (c, 8, 8))
        hf = (dh_d @ HMC).reshape(c, 8, 8)
        if self.feedforward == "current":
            return AffineLaw(G, -hf, np.zeros((c, 8)))
        return AffineLaw(G, None, -(hf @ h_d[..., None])[..., 0])

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "feedforward": self.feedforward}


class LQRController(Controller):
    """DQ-LQR from a schedule: ``u_k = -R_k^-1 (P_k e + xi_k)`` (Eqs. (8), (10), (14))."""

    kind = "lqr"

    def __init__(self, schedule: Schedule, pinv: Pseudoinverse | None = None) -> None:
        super().__init__(pinv)
        self.schedule = schedule

    def law(self, steps: slice, h_d: Array, dh_d: Array) -> AffineLaw:
        s = self.schedule
        return AffineLaw(s.gains(steps), None, s.feedforward[steps])

    def check_grid(self, n_steps: int, step: float) -> None:
        s = self.schedule
        if s.n_steps != n_steps or abs(s.step - step) > 1e-12 * max(1.0, step):
            raise ScheduleError(
                f"schedule grid ({s.n_steps} steps of {s.step:g} s, horizon {s.horizon:g} s) does "
                f"not match the simulation ({n_steps} steps of {step:g} s, horizon "
                f"{n_steps * step:g} s); plan again with the same horizon and step"
            )
        from dqlqr.stiffness import check_closed_loop, max_feedback_gain

        gain, where = max_feedback_gain(s)
        check_closed_loop(gain, step, f"lambda_max(R^-1 P) at t = {where:g} s")

    def describe(self) -> dict[str, Any]:
        meta = self.schedule.meta
        return {**super().describe(), "weights": meta.get("weights"), "solver": meta.get("solver")}
