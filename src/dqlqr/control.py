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
from abc import ABC, abstractmethod
from dataclasses import dataclass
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
# H8-(x) C8 is linear in x: (x @ _HMC).reshape(8, 8); entries 0 and +-1, so exact
_HMC = np.stack([(dq.hminus(np.eye(8)[j]) * _C8).ravel() for j in range(8)])
_HMC.setflags(write=False)
_ONE = dq.ONE
#: ``cond(N)^2`` up to which the normal equations replace the SVD (error ``<= 1e4 eps``).
_NORMAL_COND2 = 1e4


def hminus_c8(x: Array) -> Array:
    """``H8-(x) C8`` (8, 8) of one dual quaternion ``x`` (8,): ``vec(y* x) = H8-(x) C8 vec y``."""
    return (x @ _HMC).reshape(8, 8)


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
        if N.shape[1] > TASK_RANK:  # redundant: N^T N is singular by construction
            return self.solve_svd(N, b)
        lapack = _lapack()
        Nt = N.T
        G = Nt @ N
        w = lapack.dsyevd(G, compute_v=0)[0].tolist()
        lo = w[0]
        if lo >= (1.01 * self.threshold) ** 2 and lo * _NORMAL_COND2 >= w[-1]:
            _, x, info = lapack.dposv(G, Nt @ b, overwrite_a=1, overwrite_b=1)
            if info == 0:
                return x, math.sqrt(lo)
        return self.solve_svd(N, b)

    def solve_svd(self, N: Array, b: Array) -> tuple[Array, float]:
        """:meth:`solve` always by the SVD: ``N^+ = V diag(inv(s)) U^T``."""
        U, s, Vt = np.linalg.svd(N, full_matrices=False)
        if s.size > TASK_RANK:  # beyond the 6th, zero by construction: the null space
            U, s, Vt = U[:, :TASK_RANK], s[:TASK_RANK], Vt[:TASK_RANK]
        s_min = float(s[-1])
        if s_min < self.threshold:
            lam2 = (1.0 - (s_min / self.threshold) ** 2) * self.damping**2
            inv = s / (s * s + lam2)
        else:
            inv = np.where(s > 1e-12 * s[0], 1.0 / np.where(s > 0, s, 1.0), 0.0)
        return Vt.T @ (inv * (U.T @ b)), s_min


class Controller(ABC):
    """A task-space controller. Subclasses implement :meth:`task_command`."""

    kind: str = "controller"

    def __init__(self, pinv: Pseudoinverse | None = None) -> None:
        self.pinv = pinv if pinv is not None else Pseudoinverse()

    @abstractmethod
    def task_command(self, k: int, e: Array, h: Array, h_d: Array, dh_d: Array) -> Array:
        """The task-space command ``u`` (8,) at grid step ``k`` for the error ``e``."""

    def describe(self) -> dict[str, Any]:
        """JSON-able description for metadata."""
        return {"kind": self.kind, "threshold": self.pinv.threshold, "damping": self.pinv.damping}

    def check_grid(self, n_steps: int, step: float) -> None:  # noqa: B027 -- optional hook
        """Raise if the controller cannot run on the grid ``t_k = k step``, ``k = 0..n_steps``.

        Stateless controllers run on any grid; the LQR controller checks its schedule's.
        """

    def command(
        self, k: int, h: ArrayLike, J: ArrayLike, h_d: ArrayLike, dh_d: ArrayLike
    ) -> Command:
        """``qdot = -N^+ u`` with ``N = H8-(h_d) C8 J`` and ``u`` from :meth:`task_command`."""
        h, J, h_d, dh_d = _floats(h), _floats(J), _floats(h_d), _floats(dh_d)
        hc = hminus_c8(h_d)
        e = _ONE - hc @ h  # Eq. (4): e = 1 - h* h_d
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

    def task_command(self, k: int, e: Array, h: Array, h_d: Array, dh_d: Array) -> Array:
        return -self.k * e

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

    def task_command(self, k: int, e: Array, h: Array, h_d: Array, dh_d: Array) -> Array:
        x = h if self.feedforward == "current" else h_d
        return hminus_c8(dh_d) @ x - self.k * e  # -(K e - vec(x* dh_d))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "feedforward": self.feedforward}


class LQRController(Controller):
    """DQ-LQR from a schedule: ``u_k = -R_k^-1 (P_k e + xi_k)`` (Eqs. (8), (10), (14))."""

    kind = "lqr"

    def __init__(self, schedule: Schedule, pinv: Pseudoinverse | None = None) -> None:
        super().__init__(pinv)
        self.schedule = schedule

    def task_command(self, k: int, e: Array, h: Array, h_d: Array, dh_d: Array) -> Array:
        return self.schedule.command(k, e)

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
