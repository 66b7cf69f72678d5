r"""The cost of a run on its grid: the quadratic cost of Eq. (6), stated once.

On the grid ``t_k = k tau``, ``k = 0..N``, a run (the joint positions ``q_k`` and the joint
velocities ``qdot_k`` the arm followed) costs

    ``J = tau sum_{k=0}^{N-1} (e_k' Q_k e_k + u_k' R_k u_k) + e_N' S e_N``

with ``Q_k = Q(t_k)``, ``R_k = R(t_k)``, the invariant error ``e_k = 1 - h_k* h_d,k`` (Eq. (4))
and the task-space velocity the arm *realises*, ``u_k = -N_k qdot_k``, ``N_k = H8-(h_d,k) C8
J_k`` (Eq. (5)). That ``u`` is not the controller's command ``u`` of the trace: the arm follows
``qdot = N^+ u``, so it realises ``-N N^+ u`` (the projection of the command onto what the joints
can do), and after joint limits or a posture term whatever ``qdot`` really was.

The pose of a drifting base enters through one constant matrix per grid point: with
``h_k = h_b,k FK(q_k)``, ``vec(h_k* h_d,k) = H8-(h_d,k) C8 H8+(h_b,k) vec FK(q_k)``, so

    ``e_k = 1 - M_k vec FK(q_k)``, ``N_k = M_k J_FK(q_k)``, ``M_k = s_k H8-(h_d,k) C8 H8+(h_b,k)``

(``H8+(h_b) = I`` without a drift; ``s_k = +-1`` the sign the run gave the pose, see
:func:`task_maps`). :class:`TrackingCost` holds these per-node data, and the nonlinear optimal
control problem (:mod:`dqlqr.ocp`) is built from the same object, so the two statements of the
problem are one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr import sign
from dqlqr.errors import InputError
from dqlqr.grid import chunks

if TYPE_CHECKING:
    from dqlqr.disturbance import BaseDrift
    from dqlqr.robot import Robot
    from dqlqr.weights import Weights

Array = NDArray[np.float64]


#: The joint-speed regulariser ``eps`` the nonlinear problem of this cost adds (:mod:`dqlqr.ocp`;
#: why ``1e-6``: its docstring). Here, with the problem's other Crocoddyl-free parts, so that
#: reading it needs no Crocoddyl.
DEFAULT_EPS = 1e-6


def check_one_coordinate_joints(robot: Robot) -> None:
    """Raise :class:`~dqlqr.errors.InputError` unless every joint of ``robot`` has one
    coordinate (``nq == nv``: revolute, prismatic), as the nonlinear problem's state ``q`` with
    ``q_{k+1} = q_k + tau qdot_k`` (:mod:`dqlqr.ocp`) needs."""
    if robot.nq != robot.nv:
        raise InputError(
            f"robot {robot.name!r}: the optimality study needs joints of one coordinate each "
            f"(nq == nv: revolute, prismatic), this arm has nq = {robot.nq}, nv = {robot.nv}"
        )


def task_maps(h_d: ArrayLike, h_base: ArrayLike | None = None) -> Array:
    """``M_k = H8-(h_d,k) C8 H8+(h_b,k)`` (K, 8, 8): ``vec(h_k* h_d,k) = M_k vec FK(q_k)``.

    ``h_base`` (K, 8) is the base pose of a drifting base, or None (the identity).
    """
    M = np.asarray(h_d, dtype=np.float64) @ dq.HMC  # vec(H8-(h_d,k) C8), exact
    M = M.reshape(M.shape[:-1] + (8, 8))
    if h_base is not None:
        M = M @ dq.hplus(h_base)
    return np.asarray(M, dtype=np.float64)


@dataclass(frozen=True)
class TrackingCost:
    """The weights and reference of :math:`J` on one grid, node by node (module docstring).

    Attributes
    ----------
    t
        The grid ``t_k`` (N+1,), s.
    M
        ``M_k`` (N+1, 8, 8), with the run's pose sign ``s_k`` folded in.
    Q, R
        ``Q(t_k)``, ``R(t_k)`` (N, 8, 8) for the running nodes ``k = 0..N-1``.
    S
        The terminal weight (8, 8).
    C
        The feed-forward LQR's ``c_k`` (N, 8), whose ``R`` weighs ``u_k + c_k``; None otherwise.
    W
        The rate-penalised LQR's ``W(t_k)`` (N, 8, 8): the running cost adds ``w_k' W_k w_k``,
        ``w_k = (u_k - u_{k-1}) / tau``, ``u_{-1}`` = :attr:`u_start`; None otherwise.
    u_start
        ``u_{-1}`` (8,) (zero from rest).
    """

    t: Array
    M: Array
    Q: Array
    R: Array
    S: Array
    C: Array | None = None
    W: Array | None = None
    u_start: Array | None = None

    @property
    def step(self) -> float:
        """``tau`` in seconds."""
        return float(self.t[1] - self.t[0])

    @property
    def n_steps(self) -> int:
        """``N``."""
        return int(self.t.size - 1)

    @classmethod
    def from_trace(
        cls,
        trace: Any,
        weights: Weights,
        robot: Robot,
        disturbance: BaseDrift | None = None,
    ) -> TrackingCost:
        """The cost of the grid, reference and weights ``trace`` ran on.

        The reference is the trace's ``h_d`` (the one the run tracked, sign-aligned with the
        start), and the pose sign ``s_k`` is the run's: ``h_b,k FK(q_k)`` taken on the side of
        the trace's ``h_k`` (:func:`dqlqr.sign.continuous`), so a pose the loop negated for
        continuity is negated here too.
        """
        fk, _ = kinematics(robot, trace.q)
        return cls.for_run(trace, weights, fk, disturbance)

    @classmethod
    def for_run(
        cls,
        trace: Any,
        weights: Weights,
        fk: ArrayLike,
        disturbance: BaseDrift | None = None,
        trajectory: Any = None,
        modelled: Any = None,
    ) -> TrackingCost:
        """:meth:`from_trace` with the tool poses ``fk = FK(q_k)`` (N+1, 8) already computed;
        ``trajectory`` and ``modelled`` (the modelled disturbance) give the feed-forward LQR's
        ``c_k`` (:func:`cost`)."""
        t = np.asarray(trace.t, dtype=np.float64)
        if t.ndim != 1 or t.size < 2:
            raise InputError(f"trace: t must be a vector of >= 2 times, got shape {t.shape}")
        h_base = _base_poses(disturbance, t)
        M = task_maps(trace.h_d, h_base)
        h = np.asarray(fk) if h_base is None else dq.mul(h_base, fk)
        signs = sign.continuous(h, np.asarray(trace.h, dtype=np.float64))
        start = (getattr(trace, "meta", None) or {}).get("u_start")
        return cls.build(t, weights, M * signs[:, None, None], trajectory, modelled, start)

    @classmethod
    def build(
        cls,
        t: ArrayLike,
        weights: Weights,
        M: ArrayLike,
        trajectory: Any = None,
        modelled: Any = None,
        u_start: ArrayLike | None = None,
    ) -> TrackingCost:
        """From the grid ``t`` (N+1,), the weights and the maps ``M`` (N+1, 8, 8) (and, for the
        feed-forward LQR, the reference: :func:`cost`)."""
        tt = np.asarray(t, dtype=np.float64)
        MM = np.asarray(M, dtype=np.float64)
        if MM.shape != (tt.size, 8, 8):
            raise InputError(f"M: expected shape ({tt.size}, 8, 8), got {MM.shape}")
        C = W = start = None
        if weights.feedforward:
            if trajectory is None:
                raise InputError.about("trajectory", "the feed-forward LQR's cost needs it")
            from dqlqr.planner.dynamics import error_dynamics_on

            h_d, dh_d = trajectory.sample(tt[:-1])
            C = error_dynamics_on(tt[:-1], h_d, dh_d, modelled)[1]
        if weights.rate is not None:
            W = weights.rate.at(tt[:-1])
            start = np.zeros(8) if u_start is None else np.asarray(u_start, dtype=np.float64)
        return cls(tt, MM, weights.q.at(tt[:-1]), weights.r.at(tt[:-1]), weights.S, C, W, start)

    def realised(self, J: ArrayLike, qdot: ArrayLike) -> Array:
        """``u_k = -N_k qdot_k = -M_k J_k qdot_k`` (K, 8) from the FK Jacobians ``J`` (K, 8, nv)
        and the joint velocities ``qdot`` (K, nv) of the first ``K`` nodes."""
        Jq = np.einsum("kjl,kl->kj", np.asarray(J), np.asarray(qdot))
        return -np.einsum("kij,kj->ki", self.M[: Jq.shape[0]], Jq)

    def total(self, e: ArrayLike, u: ArrayLike) -> float:
        """``J`` of the errors ``e`` (N+1, 8) and realised velocities ``u`` (N+1 or N, 8)."""
        n = self.n_steps
        ee, uu = np.asarray(e, dtype=np.float64), np.asarray(u, dtype=np.float64)[:n]
        vv = uu if self.C is None else uu + self.C  # the feed-forward LQR: R on u + c
        running = np.einsum("ki,kij,kj->", ee[:n], self.Q, ee[:n]) + np.einsum(
            "ki,kij,kj->", vv, self.R, vv
        )
        if self.W is not None:  # the rate-penalised LQR: w' W w, w = du/dt
            before = np.zeros(8) if self.u_start is None else self.u_start
            w = np.diff(uu, axis=0, prepend=before[None]) / self.step
            running += np.einsum("ki,kij,kj->", w, self.W, w)
        return float(self.step * running + ee[n] @ self.S @ ee[n])

    def rollout(self, robot: Robot, q: ArrayLike, qdot: ArrayLike) -> float:
        """``J`` of the joint path ``q`` (N+1, nq) driven by ``qdot`` (N, nv), from the robot.

        ``e_k = 1 - M_k vec FK(q_k)`` and ``u_k = -M_k J_FK(q_k) qdot_k`` recomputed from the
        kinematics (the path is taken as given: it is not checked to follow ``qdot``).
        """
        qq = np.asarray(q, dtype=np.float64)
        vv = np.asarray(qdot, dtype=np.float64)
        n = self.n_steps
        if qq.shape[0] != n + 1 or vv.shape[0] < n:
            raise InputError(
                f"rollout: expected {n + 1} configurations and {n} velocities, got "
                f"{qq.shape[0]} and {vv.shape[0]}"
            )
        fk, J = kinematics(robot, qq)
        e = dq.ONE - np.einsum("kij,kj->ki", self.M, fk)
        u = self.realised(J[:n], vv[:n])
        return self.total(e, u)


def kinematics(robot: Robot, q: ArrayLike, side_of: ArrayLike | None = None) -> tuple[Array, Array]:
    """``FK(q_k)`` (K, 8) and the pose Jacobians ``J_FK(q_k)`` (K, 8, nv) of the rows of ``q``
    (each pose on the side of the row of ``side_of``, when given:
    :meth:`dqlqr.robot.Robot.pose_and_jacobian_many`)."""
    return robot.pose_and_jacobian_many(np.asarray(q, dtype=np.float64), side_of=side_of)


def _base_poses(disturbance: BaseDrift | None, t: Array) -> Array | None:
    if disturbance is None or disturbance.is_zero:
        return None
    return np.asarray(disturbance.pose(t), dtype=np.float64)


def cost(
    trace: Any,
    weights: Weights,
    robot: Robot,
    disturbance: BaseDrift | None = None,
    trajectory: Any = None,
    modelled: Any = None,
) -> float:
    r"""The cost ``J`` of a run on its grid (module docstring), from its trace.

    ``J = tau sum_{k=0}^{N-1} (e_k' Q_k e_k + u_k' R_k u_k) + e_N' S e_N``, with ``e_k`` the
    trace's error and ``u_k = -N_k qdot_k`` the velocity the arm realised: the trace's
    ``u_arm`` (the closed loop records it), or, on a trace without it, recomputed with ``N_k =
    H8-(h_d,k) C8 J(q_k)``, the pose Jacobian ``J(q_k)`` from ``robot`` at the trace's ``q_k``
    and, for a drifting base, ``H8+(h_b,k)`` in between.

    Parameters
    ----------
    trace
        A :class:`dqlqr.loop.Trace` (``t``, ``q``, ``qdot``, ``h``, ``h_d``, ``e``).
    weights
        ``S``, ``Q(t)``, ``R(t)``: the weights of the cost (for an LQR run, the ones it was
        planned with; K and K+FF runs are scored with the scenario's).
    robot
        The arm the trace ran on.
    disturbance
        The base drift the run underwent (:attr:`dqlqr.scenario.Scenario.disturbance`), or None.
    trajectory, modelled
        The reference and the modelled disturbance (or None) of the feed-forward LQR's cost
        (``weights.feedforward``: ``R`` weighs ``u_k + c_k``, ``c`` of Eq. (5) with the modelled
        ``dc``, as the plan; ``trajectory`` needed then).

    The family's terms: with ``weights.feedforward`` the running term is
    ``(u_k + c_k)' R_k (u_k + c_k)``; with ``weights.rate`` it adds ``w_k' W_k w_k``,
    ``w_k = (u_k - u_{k-1}) / tau`` of the same realised ``u`` (``u_{-1}`` zero or
    ``meta["u_start"]``), as :class:`TrackingCost` and the nonlinear problem have it.
    """
    t = np.asarray(trace.t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"trace: t must be a vector of >= 2 times, got shape {t.shape}")
    n = t.size - 1
    tau = float(t[1] - t[0])
    u_arm = getattr(trace, "u_arm", None)
    if weights.feedforward and trajectory is None:
        raise InputError.about("trajectory", "the feed-forward LQR's cost needs the reference")
    running = 0.0
    prev: Array | None = None
    # a chunk of steps at a time: the memory stays bounded, not proportional to the horizon
    for sl in chunks(n):
        tt = t[sl]
        if u_arm is not None:  # recorded by the loop
            u = np.asarray(u_arm[sl], dtype=np.float64)
        else:
            # u enters squared: the sign of a pose (so of its Jacobian) cannot change J, and the
            # trace's own pose is the cheapest side to take it on
            _, J = kinematics(robot, trace.q[sl], side_of=trace.h[sl])
            Jq = np.einsum("kjl,kl->kj", J, np.asarray(trace.qdot[sl], dtype=np.float64))
            M = task_maps(trace.h_d[sl], _base_poses(disturbance, tt))
            u = np.einsum("kij,kj->ki", M, Jq)
        e = np.asarray(trace.e[sl], dtype=np.float64)
        ur = u  # the realised velocity, whose rate the rate-penalised LQR's W weighs
        if weights.feedforward:
            from dqlqr.planner.dynamics import error_dynamics_on

            h_d, dh_d = trajectory.sample(tt)
            u = u + error_dynamics_on(tt, h_d, dh_d, modelled)[1]
        running += float(np.sum(weights.q.quadratic(tt, e)) + np.sum(weights.r.quadratic(tt, u)))
        if weights.rate is not None:
            if prev is None:
                start = (getattr(trace, "meta", None) or {}).get("u_start")
                prev = np.zeros(8) if start is None else np.asarray(start, dtype=np.float64)
            w = np.diff(ur, axis=0, prepend=prev[None]) / tau
            running += float(np.sum(weights.rate.quadratic(tt, w)))
            prev = ur[-1]
    e_n = np.asarray(trace.e[n], dtype=np.float64)
    return float((t[1] - t[0]) * running + e_n @ weights.S @ e_n)
