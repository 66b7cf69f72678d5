r"""The error dynamics of Eq. (5) and the right-hand side of the Riccati equations, Eq. (13).

The invariant error ``e = vec(1 - h* h_d)`` obeys the affine time-varying system

.. math::

    \dot e = A e + u + c, \qquad A = H_8^-(\underline h_d^* \dot{\underline h}_d), \qquad
    c = -\mathrm{vec}(\underline h_d^* \dot{\underline h}_d),

and minimising the cost of Eq. (6) gives ``u = -R^{-1}(P e + \xi)`` with ``P`` and ``\xi``
the solutions of Eq. (13), integrated backwards from ``P(t_f) = S``, ``\xi(t_f) = 0``
(:mod:`dqlqr.planner.solvers`). They depend only on the trajectory and the weights (never on
the robot).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError
from dqlqr.trajectory import Trajectory

Array = NDArray[np.float64]


@runtime_checkable
class ModelledDisturbance(Protocol):
    """A known disturbance of the error dynamics, added to Eq. (5) as ``dA e + dc``.

    ``error_terms(t, h_d)`` gets the grid times ``(n,)`` and the reference poses ``(n, 8)`` and
    returns ``(dA (n, 8, 8), dc (n, 8))``; the planner uses ``A + dA`` and ``c + dc``.
    """

    def error_terms(self, t: Array, h_d: Array) -> tuple[Array, Array]: ...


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
    P: Array,
    xi: Array,
    A: Array,
    c: Array,
    Q: Array,
    Rinv: Array,
    lin: Array | None = None,
) -> tuple[Array, Array]:
    r"""The right-hand sides of Eq. (13) (batched over leading axes, any state dimension).

    .. math::

        \dot P = -P A - A^T P + P R^{-1} P - Q, \qquad
        \dot \xi = -A^T \xi + P R^{-1} \xi - P c - l.

    ``P`` must be symmetric (``A^T P`` is computed as ``(P A)^T``). ``lin`` is the linear term
    ``l`` of a cost ``1/2 x^T Q x + l^T x`` (None: 0). The rate law passes its 16-dimensional
    ``A_z``, ``c_z``, ``Q_z`` and ``M = B W^{-1} B^T`` in place of ``R^{-1}``.
    """
    pa = P @ A
    m = P @ Rinv
    dP = m @ P - pa - np.swapaxes(pa, -1, -2) - Q
    dxi = (m @ xi[..., None])[..., 0] - (np.swapaxes(A, -1, -2) @ xi[..., None])[..., 0]
    dxi -= (P @ c[..., None])[..., 0]
    if lin is not None:
        dxi -= lin
    return dP, dxi


def dynamics_on(
    trajectory: Trajectory, disturbance: ModelledDisturbance | None, t: Array
) -> tuple[Array, Array, Array, Array]:
    h_d, dh_d = trajectory.sample(t)
    terms = None
    if disturbance is not None:
        terms = disturbance.error_terms(t, h_d)
    a, c = error_dynamics(h_d, dh_d, terms)
    return h_d, dh_d, a, c


def error_dynamics_on(
    t: Array, h_d: Array, dh_d: Array, disturbance: ModelledDisturbance | None
) -> tuple[Array, Array]:
    """``A, c`` of Eq. (5) on the samples ``h_d, dh_d`` at ``t`` (plus the disturbance)."""
    terms = None if disturbance is None else disturbance.error_terms(t, h_d)
    return error_dynamics(h_d, dh_d, terms)
