r"""The DQ-LQR planner: error dynamics, the Riccati and feed-forward equations, the schedule.

The invariant error ``e = vec(1 - h* h_d)`` obeys the affine time-varying system of Eq. (5),

.. math::

    \dot e = A e + u + c, \qquad A = H_8^-(\underline h_d^* \dot{\underline h}_d), \qquad
    c = -\mathrm{vec}(\underline h_d^* \dot{\underline h}_d),

and minimising the cost of Eq. (6) gives ``u = -R^{-1}(P e + \xi)`` with ``P`` and ``\xi``
the solutions of Eq. (13), integrated backwards from ``P(t_f) = S``, ``\xi(t_f) = 0``. These
depend only on the trajectory and the weights (never on the robot), so they are computed once
into a :class:`Schedule` before the robot moves.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError, RunError, ScheduleError
from dqlqr.stiffness import check_step
from dqlqr.trajectory import Trajectory
from dqlqr.weights import Weights

Array = NDArray[np.float64]

#: The version of the schedule file layout written by :meth:`Schedule.save`.
FORMAT_VERSION = 1
#: The Riccati solvers :func:`plan` knows.
SOLVERS = ("euler", "rk4", "lsoda")
#: Decimals kept before hashing samples, so that last-bit noise does not change a hash.
HASH_DECIMALS = 12
_ARRAYS = ("t", "P", "xi", "Rinv", "meta")

_IU = np.triu_indices(8)
# _PACK[i, j] is the index of P[i, j] in the 36 packed upper-triangle entries
_PACK = np.zeros((8, 8), dtype=np.intp)
_PACK[_IU] = np.arange(36)
_PACK[_IU[1], _IU[0]] = np.arange(36)


@runtime_checkable
class ModelledDisturbance(Protocol):
    """A known disturbance of the error dynamics, added to Eq. (5) as ``dA e + dc``.

    ``error_terms(t, h_d)`` gets the grid times ``(n,)`` and the reference poses ``(n, 8)`` and
    returns ``(dA (n, 8, 8), dc (n, 8))``; the planner uses ``A + dA`` and ``c + dc``.
    """

    def error_terms(self, t: Array, h_d: Array) -> tuple[Array, Array]: ...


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


# ------------------------------------------------------------------------ error dynamics


def error_dynamics(
    h_d: ArrayLike,
    dh_d: ArrayLike,
    disturbance_terms: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[Array, Array]:
    r"""The matrices of the error dynamics, Eq. (5): ``de/dt = A e + u + c``.

    .. math::

        A = H_8^-(\underline h_d^* \dot{\underline h}_d) + dA, \qquad
        c = -\mathrm{vec}(\underline h_d^* \dot{\underline h}_d) + dc.

    Parameters
    ----------
    h_d, dh_d
        Reference poses and their time derivatives, ``(..., 8)``.
    disturbance_terms
        Optional ``(dA (..., 8, 8), dc (..., 8))`` of a modelled disturbance (the paper's
        "other modelled continuous disturbances", grouped into ``c`` and here also ``A``).

    Returns
    -------
    A, c
        ``(..., 8, 8)`` and ``(..., 8)``.
    """
    g = dq.mul(dq.conj(h_d), dh_d)
    a = dq.hminus(g)
    c = -g
    if disturbance_terms is not None:
        da = np.asarray(disturbance_terms[0], dtype=np.float64)
        dc = np.asarray(disturbance_terms[1], dtype=np.float64)
        if da.shape[-2:] != (8, 8) or dc.shape[-1:] != (8,):
            raise InputError(
                "disturbance_terms: expected (dA (..., 8, 8), dc (..., 8)), got shapes "
                f"{da.shape} and {dc.shape}"
            )
        a = a + da
        c = c + dc
    return a, c


def riccati_rhs(
    P: Array, xi: Array, A: Array, c: Array, Q: Array, Rinv: Array
) -> tuple[Array, Array]:
    r"""The right-hand sides of Eq. (13) (batched over leading axes).

    .. math::

        \dot P = -P A - A^T P + P R^{-1} P - Q, \qquad
        \dot \xi = -A^T \xi + P R^{-1} \xi - P c.

    ``P`` must be symmetric (``A^T P`` is computed as ``(P A)^T``).
    """
    pa = P @ A
    m = P @ Rinv
    dP = m @ P - pa - np.swapaxes(pa, -1, -2) - Q
    dxi = (m @ xi[..., None])[..., 0] - (np.swapaxes(A, -1, -2) @ xi[..., None])[..., 0]
    dxi -= (P @ c[..., None])[..., 0]
    return dP, dxi


# ---------------------------------------------------------------------------- schedule


def _hash(*arrays: Array) -> str:
    h = hashlib.sha256()
    for a in arrays:
        r = np.round(np.asarray(a, dtype=np.float64), HASH_DECIMALS) + 0.0  # + 0.0: no -0.0
        h.update(np.ascontiguousarray(r, dtype="<f8").tobytes())
    return h.hexdigest()


def reference_hash(trajectory: Trajectory, t: ArrayLike) -> str:
    """sha256 of the samples ``h_d(t_k)`` and ``dh_d/dt(t_k)``, rounded to 12 decimals."""
    h_d, dh_d = trajectory.sample(t)
    return _hash(h_d, dh_d)


def weights_hash(weights: Weights, t: ArrayLike) -> str:
    """sha256 of ``S``, ``Q(t_k)`` and ``R(t_k)`` on the grid, rounded to 12 decimals."""
    return _hash(weights.S, weights.q.at(t), weights.r.at(t))


def disturbance_hash(
    disturbance: ModelledDisturbance | None, trajectory: Trajectory, t: Array
) -> str | None:
    """sha256 of the disturbance terms ``dA, dc`` on the grid (None without a disturbance)."""
    if disturbance is None:
        return None
    h_d, _ = trajectory.sample(t)
    da, dc = disturbance.error_terms(t, h_d)
    return _hash(da, dc)


def _describe(obj: object) -> Any:
    describe = getattr(obj, "describe", None)
    if callable(describe):
        return describe()
    return None if obj is None else {"kind": type(obj).__name__}


@dataclass(eq=False)
class Schedule:
    r"""The solution of Eq. (13) on the grid ``t_k = k \tau``, ready for the controller.

    Attributes
    ----------
    t
        Grid times ``(N + 1,)``, ``t_k = k * step``.
    P
        Riccati solution ``P(t_k)`` ``(N + 1, 8, 8)``, symmetric.
    xi
        Feed-forward term ``xi(t_k)`` ``(N + 1, 8)``.
    Rinv
        ``R(t_k)^{-1}`` ``(N + 1, 8, 8)``.
    meta
        JSON-able metadata: ``format_version``, ``trajectory``, ``weights``, ``disturbance``,
        ``solver``, ``step``, ``horizon``, ``n_steps``, ``reference_hash``, ``weights_hash``,
        ``disturbance_hash``.

    The arrays are made read-only. The optimal command of Eqs. (8) and (10) is
    ``u_k = -R_k^{-1} (P_k e + xi_k)`` (:meth:`command`).
    """

    t: Array
    P: Array
    xi: Array
    Rinv: Array
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t, self.P, self.xi, self.Rinv = _validated(
            self.t, self.P, self.xi, self.Rinv, "schedule"
        )
        # K_k = R_k^-1 P_k and k_k = R_k^-1 xi_k, so that a command is one matvec and one add
        self._gain = self.Rinv @ self.P
        self._ff = (self.Rinv @ self.xi[..., None])[..., 0]
        for a in (self.t, self.P, self.xi, self.Rinv, self._gain, self._ff):
            a.setflags(write=False)

    @property
    def step(self) -> float:
        """The grid step ``tau`` in seconds."""
        return float(self.t[1] - self.t[0])

    @property
    def horizon(self) -> float:
        """The final time ``t_f = t_N`` in seconds."""
        return float(self.t[-1])

    @property
    def n_steps(self) -> int:
        """``N``: the grid has ``N + 1`` points."""
        return int(self.t.size - 1)

    @property
    def gain(self) -> Array:
        """The feedback gains ``R_k^{-1} P_k``, ``(N + 1, 8, 8)`` (read-only)."""
        return self._gain

    @property
    def feedforward(self) -> Array:
        """The feed-forward terms ``R_k^{-1} xi_k``, ``(N + 1, 8)`` (read-only)."""
        return self._ff

    def index(self, t: float) -> int:
        """The grid index ``k`` nearest to time ``t``; InputError outside ``[0, t_f]``."""
        k = round(float(t) / self.step) if np.isfinite(t) else -1
        if not 0 <= k <= self.n_steps:
            raise InputError(f"t: {t!r} s is outside the schedule's grid [0, {self.horizon:g}] s")
        return k

    def command(self, k: int, e: ArrayLike) -> Array:
        r"""The optimal task-space command at grid index ``k``, Eqs. (8) and (10).

        .. math:: u_k = -R_k^{-1} (P_k e + \xi_k)

        Parameters
        ----------
        k
            Grid index, ``0 <= k <= N``.
        e
            The error ``vec(1 - h* h_d)`` (8,).

        Returns
        -------
        u
            (8,); computed as ``-(K_k e + k_k)`` with the precomputed ``K_k = R_k^{-1} P_k``
            and ``k_k = R_k^{-1} xi_k`` (equal up to rounding), allocating only the result.
        """
        u = self._gain[k] @ e
        u += self._ff[k]
        np.negative(u, out=u)
        return u

    def commands(self, e: ArrayLike, k: ArrayLike | None = None) -> Array:
        r"""Batched :meth:`command`: ``u_k = -R_k^{-1} (P_k e_k + \xi_k)``.

        Parameters
        ----------
        e
            Errors ``(M, 8)``.
        k
            Grid indices ``(M,)``; default ``0..N`` (then ``M = N + 1``).
        """
        idx = np.arange(self.t.size) if k is None else np.asarray(k, dtype=np.intp)
        ee = np.asarray(e, dtype=np.float64)
        if ee.shape != idx.shape + (8,):
            raise InputError(f"e: expected shape {idx.shape + (8,)}, got {ee.shape}")
        return -((self._gain[idx] @ ee[..., None])[..., 0] + self._ff[idx])

    # ------------------------------------------------------------------------ files

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the schedule to ``path`` as ``.npz``, atomically.

        The arrays ``t``, ``P``, ``xi``, ``Rinv`` and ``meta`` (a JSON string) go to a temporary
        file in the same folder, which then replaces ``path`` (:func:`os.replace`), so a
        reader never sees a half-written file.

        Raises
        ------
        InputError
            If the folder does not exist.
        """
        path = Path(path)
        folder = path.parent
        if not folder.is_dir():
            raise InputError(f"schedule: the folder {str(folder)!r} does not exist")
        meta = json.dumps(self.meta, sort_keys=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, t=self.t, P=self.P, xi=self.xi, Rinv=self.Rinv, meta=np.array(meta))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Schedule:
        """Read a schedule written by :meth:`save`, checking it thoroughly.

        Raises
        ------
        ScheduleError
            Naming the file, if it is missing or unreadable, not a valid ``.npz``
            (corrupted, truncated), lacks an array, has inconsistent shapes, non-finite values,
            an asymmetric ``P``, an invalid grid, or ``meta`` that is not JSON of format
            version 1.
        """
        path = Path(path)
        name = f"schedule file {str(path)!r}"
        if not path.exists():
            raise ScheduleError(f"{name} does not exist")
        if not path.is_file():
            raise ScheduleError(f"{name} is not a file")
        arrays: dict[str, np.ndarray] = {}
        try:
            # open the file here: np.load leaks its own handle when the zip is unreadable
            with open(path, "rb") as f:
                z = np.load(f, allow_pickle=False)
                if not isinstance(z, np.lib.npyio.NpzFile):
                    raise ScheduleError(f"{name} is not an .npz archive (a single .npy array?)")
                with z:
                    missing = [k for k in _ARRAYS if k not in z.files]
                    if missing:
                        raise ScheduleError(
                            f"{name} lacks the arrays {missing} (has {sorted(z.files)}); "
                            "write it with `dqlqr plan`"
                        )
                    for k in _ARRAYS:
                        arrays[k] = z[k]
        except ScheduleError:
            raise
        except PermissionError as exc:
            raise ScheduleError(f"{name} cannot be read ({exc.strerror})") from None
        except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, KeyError) as exc:
            raise ScheduleError(
                f"{name} is not a valid .npz schedule (corrupted or truncated?): {exc}"
            ) from None
        meta_arr = arrays.pop("meta")
        if meta_arr.shape != () or meta_arr.dtype.kind != "U":
            raise ScheduleError(f"{name}: 'meta' must be a JSON string")
        try:
            meta = json.loads(str(meta_arr))
        except json.JSONDecodeError as exc:
            raise ScheduleError(f"{name}: 'meta' is not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ScheduleError(f"{name}: 'meta' must be a JSON object")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ScheduleError(
                f"{name}: format_version is {meta.get('format_version')!r}, this dqlqr reads "
                f"version {FORMAT_VERSION}; plan it again"
            )
        for k in ("step", "horizon", "solver", "reference_hash", "weights_hash"):
            if k not in meta:
                raise ScheduleError(f"{name}: 'meta' lacks the key {k!r}")
        t, P, xi, Rinv = _validated(arrays["t"], arrays["P"], arrays["xi"], arrays["Rinv"], name)
        for k, have in (("step", float(t[1] - t[0])), ("horizon", float(t[-1]))):
            want = meta[k]
            if not isinstance(want, int | float) or abs(have - want) > 1e-9 * max(1.0, abs(want)):
                raise ScheduleError(f"{name}: meta {k} = {want!r} but the grid has {have!r}")
        return cls(t=t, P=P, xi=xi, Rinv=Rinv, meta=meta)

    def check_matches(
        self,
        trajectory: Trajectory,
        weights: Weights,
        step: float,
        horizon: float,
        disturbance: ModelledDisturbance | None = None,
    ) -> None:
        """Raise :class:`ScheduleError` unless this schedule was planned for these inputs.

        Checks, in order: the step, the horizon (so the grid), the reference hash (the
        trajectory sampled on the grid), the weights hash and the disturbance hash.
        """
        tol = 1e-9 * max(1.0, abs(horizon))
        if abs(self.step - step) > 1e-9 * abs(step):
            raise ScheduleError(
                f"step differs: the schedule has {self.step:g} s, asked for {step:g} s"
            )
        if abs(self.horizon - horizon) > tol:
            raise ScheduleError(
                f"horizon differs: the schedule has {self.horizon:g} s, asked for {horizon:g} s"
            )
        t = self.t
        if np.abs(_times(self.n_steps, step) - t).max() > tol:
            raise ScheduleError("grid differs: the schedule's times are not k * step")
        got = reference_hash(trajectory, t)
        if got != self.meta.get("reference_hash"):
            raise ScheduleError(
                "reference hash differs: the schedule was planned for another trajectory "
                f"(schedule: {self.meta.get('trajectory')}, given: {_describe(trajectory)})"
            )
        if weights_hash(weights, t) != self.meta.get("weights_hash"):
            raise ScheduleError(
                "weights hash differs: the schedule was planned with other weights "
                f"(schedule: {self.meta.get('weights')}, given: {weights.describe()})"
            )
        if disturbance_hash(disturbance, trajectory, t) != self.meta.get("disturbance_hash"):
            raise ScheduleError(
                "disturbance hash differs: the schedule was planned with another modelled "
                f"disturbance (schedule: {self.meta.get('disturbance')}, "
                f"given: {_describe(disturbance)})"
            )


def _validated(t: Any, P: Any, xi: Any, Rinv: Any, name: str) -> tuple[Array, Array, Array, Array]:
    """Shape, dtype, finiteness, grid and symmetry checks shared by the constructor and load."""
    out = []
    for k, a in (("t", t), ("P", P), ("xi", xi), ("Rinv", Rinv)):
        arr = np.asarray(a)
        if arr.dtype.kind not in "fiu":
            raise ScheduleError(f"{name}: {k!r} must hold real numbers, got dtype {arr.dtype}")
        out.append(np.array(arr, dtype=np.float64))
    t_, P_, xi_, R_ = out
    if t_.ndim != 1 or t_.size < 2:
        raise ScheduleError(f"{name}: 't' must have shape (N + 1,) with N >= 1, got {t_.shape}")
    n = t_.size
    for k, a, want in (("P", P_, (n, 8, 8)), ("xi", xi_, (n, 8)), ("Rinv", R_, (n, 8, 8))):
        if a.shape != want:
            raise ScheduleError(
                f"{name}: {k!r} must have shape {want} for {n} times, got {a.shape}"
            )
    for k, a in (("t", t_), ("P", P_), ("xi", xi_), ("Rinv", R_)):
        if not np.all(np.isfinite(a)):
            bad = int(np.argwhere(~np.isfinite(a))[0][0])
            raise ScheduleError(f"{name}: {k!r} has NaN or inf (first at index {bad})")
    step = t_[1] - t_[0]
    if t_[0] != 0.0 or not step > 0:
        raise ScheduleError(f"{name}: 't' must start at 0 and increase, got {t_[:2].tolist()}")
    if np.abs(t_ - np.arange(n) * step).max() > 1e-9 * max(1.0, float(t_[-1])):
        raise ScheduleError(f"{name}: 't' is not the uniform grid k * step")
    for k, a in (("P", P_), ("Rinv", R_)):
        asym = np.abs(a - np.swapaxes(a, -1, -2)).max(axis=(1, 2))
        scale = np.abs(a).max(axis=(1, 2))
        bad_k = np.flatnonzero(asym > 1e-9 * scale)
        if bad_k.size:
            i = int(bad_k[0])
            raise ScheduleError(
                f"{name}: {k!r} is not symmetric at t = {t_[i]:g} s "
                f"(|M - M^T| = {asym[i]:.3g}, |M| = {scale[i]:.3g})"
            )
    return t_, P_, xi_, R_


# -------------------------------------------------------------------------------- plan


def _grid(horizon: float, step: float) -> tuple[int, Array]:
    try:
        h, s = float(horizon), float(step)
    except (TypeError, ValueError):
        raise InputError(f"horizon, step: expected numbers, got {horizon!r}, {step!r}") from None
    if not np.isfinite(h) or h <= 0:
        raise InputError(f"horizon: expected a finite time > 0 s, got {horizon!r}")
    if not np.isfinite(s) or s <= 0:
        raise InputError(f"step: expected a finite time > 0 s, got {step!r}")
    n = round(h / s)
    if n < 1 or abs(n * s - h) > 1e-9 * max(1.0, h):
        raise InputError(
            f"step: {s:g} s does not divide the horizon {h:g} s into whole steps "
            f"({h / s:.6g} steps); choose a step such as {h / max(n, 1):g} s"
        )
    return n, _times(n, s)


def _times(n: int, step: float) -> Array:
    """The grid ``t_k = k * step``, ``k = 0..n``."""
    return np.asarray(np.arange(n + 1) * step, dtype=np.float64)


def _dynamics_on(
    trajectory: Trajectory, disturbance: ModelledDisturbance | None, t: Array
) -> tuple[Array, Array, Array, Array]:
    h_d, dh_d = trajectory.sample(t)
    terms = None
    if disturbance is not None:
        terms = disturbance.error_terms(t, h_d)
    a, c = error_dynamics(h_d, dh_d, terms)
    return h_d, dh_d, a, c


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
        ``"lsoda"``: :func:`scipy.integrate.solve_ivp` with LSODA (switches to a stiff method
        when needed), on the 36 upper-triangle entries of ``P`` plus ``xi``, restarted at
        every knot of ``Q`` and ``R``; accurate also for small ``r``.
    disturbance
        A modelled disturbance adding ``(dA, dc)`` to the error dynamics, or None.
    rtol, atol
        Tolerances of ``"lsoda"`` (ignored by the others).

    Raises
    ------
    InputError
        For a bad horizon, step or solver name, or a step too large for the weights with a
        fixed-step solver (``step * 2 sqrt(lambda_max(Q R^-1)) >= 2`` for ``"euler"``,
        ``2.785`` for ``"rk4"``; see :mod:`dqlqr.stiffness`), before any work.
    TrajectoryError
        If the trajectory does not cover the horizon.
    RunError
        If the solution is not finite (the Riccati equation too stiff for the solver and
        step) or LSODA fails.
    """
    if solver not in SOLVERS:
        raise InputError(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
    n, t = _grid(horizon, step)
    trajectory.check_covers(float(t[-1]))
    check_step(solver, weights, float(t[-1]), float(step))
    if solver == "lsoda":
        # load scipy (and its own BLAS) before pinning, so the pin covers it
        import scipy.integrate
        import scipy.interpolate  # noqa: F401
    with single_blas_thread():
        return _plan(
            trajectory, weights, disturbance, n, t, float(step), float(horizon), solver, rtol, atol
        )


def _plan(
    trajectory: Trajectory,
    weights: Weights,
    disturbance: ModelledDisturbance | None,
    n: int,
    t: Array,
    step: float,
    horizon: float,
    solver: str,
    rtol: float,
    atol: float,
) -> Schedule:
    """The body of :func:`plan`, on a checked grid, BLAS pinned to one thread."""
    h_d, dh_d, A, c = _dynamics_on(trajectory, disturbance, t)
    Q = weights.q.at(t)
    Rinv = _inverse(weights.r.at(t))
    S = weights.S

    with np.errstate(over="ignore", invalid="ignore"):
        if solver == "euler":
            P, xi = _euler(A, c, Q, Rinv, S, step)
        elif solver == "rk4":
            tm = t[:-1] + 0.5 * step
            _, _, Am, cm = _dynamics_on(trajectory, disturbance, tm)
            Qm, Rinvm = weights.q.at(tm), _inverse(weights.r.at(tm))
            P, xi = _rk4(A, c, Q, Rinv, Am, cm, Qm, Rinvm, S, step)
        else:
            P, xi = _lsoda(trajectory, weights, disturbance, t, S, rtol, atol)

    bad = ~(np.isfinite(P).all(axis=(1, 2)) & np.isfinite(xi).all(axis=1))
    if bad.any():
        k = int(np.flatnonzero(bad)[-1])
        raise RunError(
            f"solver {solver!r} diverged: P or xi is not finite at t = {t[k]:g} s (integrating "
            f"backwards from {t[-1]:g} s); the Riccati equation is too stiff for this step "
            f"({step:g} s): use solver 'lsoda' or a smaller step"
        )
    meta: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "trajectory": trajectory.describe(),
        "weights": weights.describe(),
        "disturbance": _describe(disturbance),
        "solver": solver,
        "solver_options": {"rtol": rtol, "atol": atol} if solver == "lsoda" else {},
        "step": step,
        "horizon": horizon,
        "n_steps": n,
        "reference_hash": _hash(h_d, dh_d),
        "weights_hash": weights_hash(weights, t),
        "disturbance_hash": disturbance_hash(disturbance, trajectory, t),
    }
    return Schedule(t=t, P=P, xi=xi, Rinv=Rinv, meta=meta)


def _euler(A: Array, c: Array, Q: Array, Rinv: Array, S: Array, step: float) -> tuple[Array, Array]:
    r"""The paper's finite difference backwards: ``Y_k = Y_{k+1} - tau Ydot(t_{k+1}, Y_{k+1})``.

    One step, with ``P = P_{k+1}`` and everything evaluated at ``k + 1``:
    ``P_k = P + tau (P A + A^T P - P R^{-1} P + Q)``,
    ``xi_k = xi + tau (A^T xi - P R^{-1} xi + P c)``; ``P_k`` is then symmetrised.
    """
    n = A.shape[0] - 1
    P = np.empty((n + 1, 8, 8))
    xi = np.empty((n + 1, 8))
    P[n] = S
    xi[n] = 0.0
    # everything pre-multiplied by tau, so the loop does only products and sums
    tA, tQ, tRinv, tc = step * A, step * Q, step * Rinv, step * c
    tAT = np.ascontiguousarray(np.swapaxes(tA, -1, -2))
    for k in range(n, 0, -1):
        p, x = P[k], xi[k]
        pa = p @ tA[k]
        m = p @ tRinv[k]
        pn = p + pa + pa.T - m @ p + tQ[k]
        P[k - 1] = 0.5 * (pn + pn.T)
        xi[k - 1] = x + tAT[k] @ x - m @ x + p @ tc[k]
    return P, xi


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
) -> tuple[Array, Array]:
    """Classic RK4 backwards from ``t_{k+1}`` to ``t_k``, midpoint data at ``t_k + step/2``."""
    n = A.shape[0] - 1
    P = np.empty((n + 1, 8, 8))
    xi = np.empty((n + 1, 8))
    P[n] = S
    xi[n] = 0.0
    h = -step
    for k in range(n, 0, -1):
        p, x = P[k], xi[k]
        j = k - 1  # midpoint index of [t_{k-1}, t_k]
        k1p, k1x = riccati_rhs(p, x, A[k], c[k], Q[k], Rinv[k])
        k2p, k2x = riccati_rhs(p + 0.5 * h * k1p, x + 0.5 * h * k1x, Am[j], cm[j], Qm[j], Rinvm[j])
        k3p, k3x = riccati_rhs(p + 0.5 * h * k2p, x + 0.5 * h * k2x, Am[j], cm[j], Qm[j], Rinvm[j])
        k4p, k4x = riccati_rhs(p + h * k3p, x + h * k3x, A[j], c[j], Q[j], Rinv[j])
        pn = p + (h / 6.0) * (k1p + 2.0 * (k2p + k3p) + k4p)
        P[j] = 0.5 * (pn + pn.T)
        xi[j] = x + (h / 6.0) * (k1x + 2.0 * (k2x + k3x) + k4x)
    return P, xi


def _lsoda(
    trajectory: Trajectory,
    weights: Weights,
    disturbance: ModelledDisturbance | None,
    t: Array,
    S: Array,
    rtol: float,
    atol: float,
) -> tuple[Array, Array]:
    """LSODA on ``[P upper triangle (36), xi (8)]``, backwards, one segment per weight knot.

    ``A`` and ``c`` enter through a cubic spline through samples at half-step spacing
    (computed in one batched call), so the right-hand side costs a spline evaluation and a
    few 8x8 products; its interpolation error is ``O((step / 2)^4)``, far below the
    tolerances. ``Q`` is piecewise linear, so it is exact between knots; ``R^{-1}`` is
    precomputed when ``R`` is constant.
    """
    from scipy.integrate import solve_ivp
    from scipy.interpolate import CubicSpline

    n = t.size - 1
    tf = float(t[-1])
    fine = np.linspace(0.0, tf, 2 * n + 1)
    _, _, Af, cf = _dynamics_on(trajectory, disturbance, fine)
    spline = CubicSpline(fine, np.concatenate([Af.reshape(-1, 64), cf], axis=1), axis=0)
    r_const = weights.r.is_constant
    rinv0 = _inverse(weights.r.values[0])
    q, r = weights.q, weights.r

    def rhs(time: float, y: Array) -> Array:
        ac = spline(time)
        a = ac[:64].reshape(8, 8)
        cc = ac[64:]
        p = y[:36][_PACK]
        x = y[36:]
        rinv = rinv0 if r_const else _inverse(r.at(time))
        pa = p @ a
        m = p @ rinv
        dp = m @ p - pa - pa.T - q.at(time)
        dx = m @ x - a.T @ x - p @ cc
        return np.concatenate([dp[_IU], dx])

    knots = np.union1d(q.times, r.times)
    breaks = np.concatenate([[tf], knots[(knots > 0) & (knots < tf)][::-1], [0.0]])
    P = np.empty((n + 1, 8, 8))
    xi = np.empty((n + 1, 8))
    y = np.concatenate([S[_IU], np.zeros(8)])
    for t0, t1 in itertools.pairwise(breaks):
        # grid points in [t1, t0], then t1 itself, where the next segment starts
        sel = np.flatnonzero((t <= t0) & (t >= t1))[::-1]
        t_eval = t[sel]
        if not sel.size or t_eval[-1] != t1:
            t_eval = np.append(t_eval, t1)
        sol = solve_ivp(rhs, (t0, t1), y, method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol)
        if sol.status != 0 or sol.y.shape[1] != t_eval.size:
            raise RunError(
                f"solver 'lsoda' failed between t = {t1:g} and {t0:g} s: {sol.message}; "
                "try a looser rtol/atol"
            )
        ys = sol.y.T
        if sel.size and t_eval[0] == t0:
            ys[0] = y  # the start value exactly (LSODA interpolates even there)
        P[sel] = ys[: sel.size, :36][:, _PACK]
        xi[sel] = ys[: sel.size, 36:]
        y = ys[-1]
    return P, xi
