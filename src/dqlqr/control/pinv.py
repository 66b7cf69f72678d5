r"""The pseudo-inverse ``N^+`` of the control step, for one system or a batch of them.

``N^+`` is the SVD pseudo-inverse. Near a singularity, damped least squares switch on
smoothly: with the smallest singular value ``s_min`` below ``threshold``,
``lambda^2 = (1 - (s_min/threshold)^2) damping^2`` and ``N^+ = V diag(s / (s^2 + lambda^2)) U^T``
(Nakamura & Hanafusa's singularity-robust inverse). Far from singularities it is the exact
pseudo-inverse, so the paper's numbers are unchanged.

**Speed.** Far from singular (``s_min`` above the threshold, ``cond(N) <= 100``) the
pseudo-inverse of a full-column-rank ``N`` is ``(N^T N)^-1 N^T``, solved by the normal
equations (within ``cond(N)^2 eps = 1e-12`` of the SVD's). One system (:class:`Pseudoinverse`,
a real-time loop's step) takes ``s_min`` from the eigenvalues of ``N^T N`` by LAPACK; the
closed loop's ``m`` systems a step (:class:`BatchPseudoinverse`) follow ``s_min`` from step to
step by batched solves, each step's value certified within ``5e-11`` (no eigenvalue problem
per step).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]

try:  # the gufuncs behind np.linalg.eigvalsh / solve, without their per-call Python checks
    from numpy.linalg import _umath_linalg as _gufuncs

    def _eigvalsh(G: Array) -> Array:
        return np.asarray(_gufuncs.eigvalsh_lo(G, signature="d->d"))

    def _linsolve(G: Array, b: Array) -> Array:
        return np.asarray(_gufuncs.solve(G, b, signature="dd->d"))

    def _eigh(G: Array) -> tuple[Array, Array]:
        w, V = _gufuncs.eigh_lo(G, signature="d->dd")
        return np.asarray(w), np.asarray(V)

    def _cholesky(G: Array) -> Array:
        """Lower Cholesky factors; a matrix that is not positive definite gets NaN (no error)."""
        return np.asarray(_gufuncs.cholesky_lo(G, signature="d->d"))

except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _eigvalsh, _linsolve, _eigh = np.linalg.eigvalsh, np.linalg.solve, np.linalg.eigh  # type: ignore[assignment]

    def _cholesky(G: Array) -> Array:
        out = np.full_like(G, np.nan)
        for i, g in enumerate(G):
            try:
                out[i] = np.linalg.cholesky(g)
            except np.linalg.LinAlgError:
                pass
        return out


#: The largest rank of ``N`` (and of the pose Jacobian): unit dual quaternions form a
#: 6-dimensional space, so a 7-joint arm's ``N`` has a 7th singular value that is always zero.
TASK_RANK = 6

#: ``cond(N)^2`` up to which the normal equations replace the SVD (error ``<= 1e4 eps``).
_NORMAL_COND2 = 1e4


def _lapack() -> Any:
    global _LAPACK
    if _LAPACK is None:
        from scipy.linalg import lapack

        _LAPACK = lapack
    return _LAPACK


_LAPACK: Any = None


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
                raise InputError.about(name, f"expected a finite number >= 0, got {v!r}")

    def solve(self, N: Array, b: Array) -> tuple[Array, float]:
        """``(N^+ b, s_min)``: the (damped) least-squares joint velocity and ``N``'s s_min.

        Far from singular (``s_min >= 1.01 threshold`` and ``cond(N) <= 100``) by the normal
        equations (module docstring), else by the SVD; the two agree to ``1e-12``.
        """
        if N.shape[1] > TASK_RANK:
            return self.solve_svd(N, b)
        return _solve_one(N, b, self.threshold, self.damping)

    def solve_svd(self, N: Array, b: Array) -> tuple[Array, float]:
        """:meth:`solve` always by the SVD: ``N^+ = V diag(inv(s)) U^T``."""
        x, s_min = _solve_svd(
            N[None], b[None], np.array([self.threshold]), np.array([self.damping])
        )
        return x[0], float(s_min[0])


#: The relative accuracy to which :class:`BatchPseudoinverse` certifies ``s_min^2``.
_CERTIFIED = 1e-10


class BatchPseudoinverse:
    r""":meth:`Pseudoinverse.solve` for ``m`` systems at once, one pseudo-inverse each, step after
    step of a closed loop.

    **s_min without an eigenvalue solver.** Far from singular, one step costs two batched
    linear solves and a batched Cholesky factorisation, not an eigenvalue problem. With
    ``G = N^T N``, and each run's ``lambda = s_min^2`` and eigenvector ``v`` of the two steps
    before (the warm start):

    1. one solve gives both the normal equations' ``x = G^-1 N^T b`` and one step of inverse
       iteration shifted to ``sigma = 2 lambda_{k-1} - lambda_{k-2}`` (the eigenvalue
       extrapolated from the last two), ``(G - sigma I) w = v_{k-1}``: ``G`` changes little
       from a step to the next, so ``w`` is the new eigenvector to a small fraction of the
       step's change;
    2. its Rayleigh quotient ``mu = sigma + w^T v / w^T w`` is an upper bound of the new
       ``lambda_min`` (any Rayleigh quotient is, to the solve's rounding ``eps ||G||``);
    3. ``G - mu (1 - 1e-10) I`` has a Cholesky factor if and only if ``lambda_min > mu (1 -
       1e-10)``: when it has one, ``lambda_min`` is certified within ``1e-10`` relative of
       ``mu`` (``s_min`` within ``5e-11``; on the paper's runs ``mu`` is within ``1e-13`` at
       99% of the steps), and the normal equations are certified usable when also ``mu (1 -
       1e-10) >= (1.01 threshold)^2`` and ``trace(G) <= 1e4 mu (1 - 1e-10)`` (so
       ``cond(G) <= 1e4``).

    A run without a warm start (the first step), or whose certificate fails (an eigenvalue
    crossing, a jump), gets the eigenvalue problem (``eigh``) and the exact test of
    :meth:`Pseudoinverse.solve`; near singularity the SVD. Every run's numbers depend on its
    own rows only, so a run gives the same bits whatever runs share its batch.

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
        # the warm start: s_min^2 of the last two steps and the last eigenvector
        self.lam = np.full(len(pinvs), np.nan)
        self.lam_before = np.full(len(pinvs), np.nan)
        self.vec: Array | None = None

    def solve(self, N: Array, b: Array) -> tuple[Array, Array]:
        """``(x (m, nv), s_min (m,))`` for ``N (m, 8, nv)``, ``b (m, 8)``; the next call is
        taken to be the next step of the same ``m`` systems (class docstring)."""
        if self.vec is None:
            self.vec = np.zeros((N.shape[0], N.shape[2]))
        # NaN (a failed certificate, a diverged run) is handled, not warned about
        with np.errstate(invalid="ignore", divide="ignore"):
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
        """Rows ``rows`` (a slice or indices) of the batch: ``N (m, 8, nv)``, ``b (m, 8)``."""
        m, _, nv = N.shape
        if nv > TASK_RANK:  # redundant: N^T N is singular by construction
            if not math.isfinite(float(N.sum() + b.sum())):
                return self._not_finite(N, b, rows, None, None)
            return _solve_svd(N, b, self.threshold[rows], self.damping[rows])
        Nt = N.transpose(0, 2, 1)
        G = Nt @ N
        rhs = Nt @ b[..., None]
        if not math.isfinite(float(G.sum() + rhs.sum())):
            return self._not_finite(N, b, rows, G, rhs)
        assert self.vec is not None
        lam, vec = self.lam[rows], self.vec[rows]
        # the eigenvalue extrapolated from the last two steps (the last one at a restart)
        shift = 2.0 * lam - self.lam_before[rows]
        self.lam_before[rows] = lam
        warm = None
        if not math.isfinite(float(shift.sum())):
            warm = np.isfinite(lam)
            shift = np.where(np.isfinite(shift), shift, np.where(warm, lam, 0.0))
        if warm is None or warm.any():
            # one solve: the normal equations and the shifted inverse iteration
            A = np.empty((2 * m, nv, nv))
            A[:m] = G
            A[m:] = G
            A[m:].reshape(m, nv * nv)[:, :: nv + 1] -= shift[:, None]
            B = np.empty((2 * m, nv, 1))
            B[:m] = rhs
            B[m:, :, 0] = vec
            X = _linsolve(A, B)[..., 0]
            x, w = X[:m], X[m:]
            ww = (w * w).sum(axis=1)
            mu = shift + (w * vec).sum(axis=1) / ww
            low = mu * (1.0 - _CERTIFIED)
            # the certificate: G - low I positive definite (NaN otherwise), and the bounds
            C = G.reshape(m, nv * nv).copy()
            trace = C[:, :: nv + 1].sum(axis=1)
            C[:, :: nv + 1] -= low[:, None]
            ok = (_cholesky(C.reshape(m, nv, nv))[:, -1, -1] > 0.0) & (
                np.minimum(low - self.min2[rows], _NORMAL_COND2 * low - trace) >= 0.0
            )
            if warm is not None:
                ok &= warm
        else:  # no warm start at all: the first step
            x, ok = _linsolve(G, rhs)[..., 0], warm
        if ok.all():
            self.lam[rows] = mu
            self.vec[rows] = w / np.sqrt(ww)[:, None]
            return x, np.sqrt(mu)
        # the rows not certified: the eigenvalue problem, and the exact test
        idx = np.arange(self.lam.size)[rows]
        s_min = np.empty(m)
        if ok.any():
            self.lam[idx[ok]] = mu[ok]
            self.vec[idx[ok]] = w[ok] / np.sqrt(ww[ok])[:, None]
            s_min[ok] = np.sqrt(mu[ok])
        bad = ~ok
        lo_all, V = _eigh(G[bad])
        lo = lo_all[:, 0]
        self.lam[idx[bad]] = lo
        self.vec[idx[bad]] = V[:, :, 0]
        s_min[bad] = np.sqrt(lo)
        near = (lo < self.min2[idx[bad]]) | (lo * _NORMAL_COND2 < lo_all[:, -1])
        if near.any():  # near singular: the SVD, damped below the threshold
            at = np.flatnonzero(bad)[near]
            x[at], s_min[at] = _solve_svd(
                N[at], b[at], self.threshold[idx[at]], self.damping[idx[at]]
            )
        return x, s_min

    def _not_finite(
        self, N: Array, b: Array, rows: Any, G: Array | None, rhs: Array | None
    ) -> tuple[Array, Array]:
        """A run gone non-finite (diverged) gets NaN; the others are solved as they would be."""
        m, _, nv = N.shape
        good = np.isfinite(N).all(axis=(1, 2)) & np.isfinite(b).all(axis=1)
        if G is not None and rhs is not None:
            good &= np.isfinite(G).all(axis=(1, 2)) & np.isfinite(rhs).all(axis=(1, 2))
        x, s_min = np.full((m, nv), np.nan), np.full(m, np.nan)
        if good.any():
            idx = np.arange(self.lam.size)[rows]
            x[good], s_min[good] = self._solve(N[good], b[good], idx[good])
        return x, s_min


def _solve_one(N: Array, b: Array, threshold: float, damping: float) -> tuple[Array, float]:
    """One system ``N (8, nv <= 6)``, ``b (8,)``: the normal equations by LAPACK when far from
    singular (module docstring), else the SVD."""
    syevd, posv = _ONE or _one()
    Nt = N.T
    G = Nt.dot(N)  # ndarray.dot, not @: the same product, less call overhead
    eig = syevd(G, 0)[0]  # compute_v = 0 (positional: f2py parses it faster than a keyword)
    low = float(eig[0])
    if low >= (1.01 * threshold) ** 2 and low * _NORMAL_COND2 >= eig[-1]:
        _, x, info = posv(G, Nt.dot(b), 0, 1, 1)  # lower = 0, overwrite_a, overwrite_b
        if info == 0:
            return x, math.sqrt(low)
    elif not math.isfinite(low):  # N is not finite (the SVD would raise): NaN, as a diverged run
        return np.full(N.shape[1], np.nan), math.nan
    xs, s_min = _solve_svd(N[None], b[None], np.array([threshold]), np.array([damping]))
    return xs[0], float(s_min[0])


#: LAPACK's ``dsyevd`` and ``dposv`` (scipy's wrappers), looked up once (:func:`_one`).
_ONE: tuple[Any, Any] | None = None


def _one() -> tuple[Any, Any]:
    global _ONE
    lapack = _lapack()
    _ONE = (lapack.dsyevd, lapack.dposv)
    return _ONE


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
