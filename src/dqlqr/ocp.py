r"""The nonlinear optimal control problem of the cost ``J``, as Crocoddyl action models.

The closed-form DQ-LQR is optimal for the error dynamics ``de/dt = A e + u + c`` in continuous
time with a free 8-vector ``u``; the arm realises only ``u = -N qdot`` at its control step. On the
real kinematics the same cost (:mod:`dqlqr.cost`) is the discrete-time problem

    ``min_{qdot_0..qdot_{N-1}} sum_{k=0}^{N-1} l_k(q_k, qdot_k) + l_N(q_N)``
    ``s.t.  q_{k+1} = integrate(q_k, qdot_k tau)``,  ``q_0`` given,

    ``l_k = tau (e_k' Q_k e_k + u_k' R_k u_k + eps ||qdot_k||^2)``,   ``l_N = e_N' S e_N``,

with ``e_k = 1 - M_k vec FK(q_k)`` and ``u_k = -N_k qdot_k = -M_k J(q_k) qdot_k`` (state ``q``,
control ``qdot``). With ``eps = 0`` its cost is exactly ``J``. The regulariser
``tau eps ||qdot||^2`` (inside the ``tau``, so that one ``eps`` means the same on any grid) is
there because the task-space cost does not see every joint motion: ``u' R u = qdot' N' R N qdot``,
and where ``N`` loses rank (a singularity; at the wrist's, ``theta5 = 0``, the counter-rotation
of joints 4 and 6) a joint motion costs nothing, so a solver started far from the run can drift
into a minimum through a near-singular configuration. On the paper scenario at 10 ms a cold
start with ``eps = 0`` converges to such a minimum, 1.45% *above* the LQR run (the smallest
singular value of ``N`` 0.005 against the run's 0.053); with the default
:data:`dqlqr.cost.DEFAULT_EPS` (``1e-6``, a thousandth of the paper's smallest ``r``) it
finds the warm start's optimum, and the warm-started gap of the paper's 1 ms run moves by 0.001
points (0.0814% to 0.0805%).

Each node is a residual ``r_k`` with ``l_k = (1/2) ||r_k||^2``,

    ``r_k = sqrt(2 tau) [Q_k^(1/2) e_k;  R_k^(1/2) u_k;  sqrt(eps) qdot_k]``,
    ``r_N = sqrt(2) S^(1/2) e_N``,

and the derivatives are analytic:

- ``de/dq = -M J = -N`` exactly (``J`` the pose Jacobian, ``vec(dh/dt) = J qdot``);
- ``du/dqdot = -N``; ``du/dq = -M dJ/dt``: for a chain of one-coordinate joints ``J qdot`` is the
  derivative of ``FK`` along ``qdot``, so its derivative in ``q`` is the symmetric second
  derivative, ``d(J qdot)/dq = dJ/dt`` (the Jacobian's time variation at velocity ``qdot``), from
  Pinocchio's ``WORLD`` Jacobian and its time variation: with ``X = [0; J_w; 0; J_v + p x J_w]``,
  ``J = (1/2) H8-(h) X`` and ``dJ/dt = (1/2) (H8-(J qdot) X + H8-(h) dX/dt)``;
- the gradient is exact, ``l_x = r_x' r``, ``l_u = r_u' r``; the Hessians are Gauss-Newton,
  ``l_xx = r_x' r_x``, ``l_xu = r_x' r_u``, ``l_uu = r_u' r_u`` (what Crocoddyl's own residual
  costs use; the terms with the second derivatives of ``e`` and ``u``, weighted by the residual,
  are left out: they vanish where the residual does);
- the dynamics: ``F_x = I``, ``F_u = tau I`` (arms whose joints each have one coordinate,
  ``nq == nv``: revolute and prismatic; ``integrate`` is then ``q + tau qdot``).

**The LQR family's costs** (:class:`FamilyRunningModel`). The feed-forward LQR's ``R`` weighs
``u_k + c_k``: its residual is ``sqrt(2 tau) R_k^(1/2) (u_k + c_k)``, the same derivatives. The
rate-penalised LQR's adds ``sqrt(2 tau) W_k^(1/2) (u_k - u_{k-1}) / tau``: the state becomes
``x = [q; u_prev]`` (``u_prev`` the previous node's realised ``u``, ``u_{-1}`` at the start),
``x_{k+1} = [q_k + tau qdot_k; u_k]``, so ``F_x = [[I, 0], [-M dJ/dt, 0]]`` and
``F_u = [[tau I], [-M J]]``; the terminal node ignores ``u_prev`` (``S_z = diag(S, 0)``).

This module imports :mod:`crocoddyl` (the ``dqlqr[optimal]`` extra); :mod:`dqlqr.optimality`
imports it only when it is used.
"""

from __future__ import annotations

from typing import Any

import crocoddyl
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.cost import DEFAULT_EPS, TrackingCost, check_one_coordinate_joints
from dqlqr.errors import InputError
from dqlqr.robot import Robot

Array = NDArray[np.float64]


#: ``C8``'s diagonal: ``H8-(x) = (H8-(x) C8) C8`` scales the columns of :func:`dq.hminus_c8` by it
#: (one product with a constant tensor per node, much cheaper than building ``H8-(x)``).
_C8 = np.diag(dq.C8).copy()


def _sqrtm_psd(A: Array) -> Array:
    """The symmetric square roots of positive semi-definite matrices ``A`` (..., n, n)."""
    w, V = np.linalg.eigh(A)
    return np.asarray((V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]) @ np.swapaxes(V, -1, -2))


class Kinematics:
    """The pose ``h``, pose Jacobian ``J`` and its time variation ``dJ/dt`` of one arm.

    ``h`` and ``J`` are :meth:`dqlqr.robot.Robot.pose_and_jacobian`'s; ``dJ/dt`` comes from
    Pinocchio's ``WORLD`` Jacobian ``[J_v + p x J_w; J_w]`` and its time variation, on a
    Pinocchio data of its own.
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.fid = robot.frame_id
        self.world = pin.ReferenceFrame.WORLD
        self.X = np.zeros((8, robot.nv))
        self.dX = np.zeros((8, robot.nv))

    def pose_jacobian_rate(self, q: Array, v: Array) -> tuple[Array, Array, Array]:
        """``(h, J, dJ/dt)`` at ``q`` and joint velocity ``v``: (8,), (8, nv), (8, nv).

        ``dJ/dt = (1/2) (H8-(J v) X + H8-(h) dX/dt)`` with ``X = [0; J_w; 0; J_v + p x J_w]``.
        """
        h, J = self.robot.pose_and_jacobian(q)
        model, data, fid, world = self.model, self.data, self.fid, self.world
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        J6 = pin.getFrameJacobian(model, data, fid, world)
        dJ6 = pin.getFrameJacobianTimeVariation(model, data, fid, world)
        X, dX = self.X, self.dX
        X[1:4], X[5:8] = J6[3:], J6[:3]
        dX[1:4], dX[5:8] = dJ6[3:], dJ6[:3]
        Hv = dq.hminus_c8(J @ v) * _C8
        Hh = dq.hminus_c8(h) * _C8
        return h, J, 0.5 * (Hv @ X + Hh @ dX)


class RunningModel(crocoddyl.ActionModelAbstract):
    r"""A running node ``k``: state ``q``, control ``qdot``, ``q_{k+1} = q_k + tau qdot_k``,
    cost ``l_k = (1/2) ||r_k||^2`` (module docstring).

    Parameters
    ----------
    kinematics
        The arm's kinematics (shared by the nodes).
    M
        ``M_k`` (8, 8) of :class:`dqlqr.cost.TrackingCost`.
    Wq, Wr
        ``sqrt(2 tau) Q_k^(1/2)`` and ``sqrt(2 tau) R_k^(1/2)`` (8, 8).
    step, eps
        ``tau`` (s) and the regulariser ``eps >= 0``.
    """

    def __init__(
        self, kinematics: Kinematics, M: Array, Wq: Array, Wr: Array, step: float, eps: float
    ) -> None:
        nv = kinematics.robot.nv
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nv), nv, 16 + nv)
        self.kin = kinematics
        self.step = float(step)
        self.A = Wq @ M  # r_e = Wq e = Wq (1 - M FK) = a - A FK
        self.a = Wq[:, 0].copy()
        self.B = Wr @ M  # r_u = Wr u = -B J qdot
        self.w = float(np.sqrt(2.0 * step * eps))
        self.Fx = np.eye(nv)
        self.Fu = self.step * np.eye(nv)
        self.Ieps = self.w**2 * np.eye(nv)

    def calc(self, data: Any, x: Array, u: Array) -> None:
        h, J = self.kin.robot.pose_and_jacobian(x)
        r = np.concatenate((self.a - self.A @ h, -self.B @ (J @ u), self.w * u))
        data.xnext = x + self.step * u
        data.r = r
        data.cost = 0.5 * float(r @ r)

    def calcDiff(self, data: Any, x: Array, u: Array) -> None:
        h, J, dJ = self.kin.pose_jacobian_rate(x, u)
        BJ = self.B @ J
        ru = -BJ @ u
        # r_x = [-A J; -B dJ/dt; 0] (de/dq = -N), r_u = [0; -B J; w I]
        Rx = -np.vstack((self.A @ J, self.B @ dJ))
        data.Lx = Rx.T @ np.concatenate((self.a - self.A @ h, ru))
        data.Lu = self.Ieps @ u - BJ.T @ ru
        data.Lxx = Rx.T @ Rx
        data.Lxu = -Rx[8:].T @ BJ
        data.Luu = BJ.T @ BJ + self.Ieps

    def createData(self) -> Any:
        """Crocoddyl's data, with the constant dynamics derivatives ``F_x = I``, ``F_u = tau I``."""
        data = crocoddyl.ActionModelAbstract.createData(self)
        data.Fx = self.Fx
        data.Fu = self.Fu
        return data


class FamilyRunningModel(RunningModel):
    """:class:`RunningModel` with the LQR family's terms (module docstring): ``offset`` is
    ``sqrt(2 tau) R_k^(1/2) c_k`` (8,) or None, ``Ww`` is ``sqrt(2 tau) W_k^(1/2) / tau`` (8, 8)
    or None (then the state is ``q`` alone, as :class:`RunningModel`'s)."""

    def __init__(
        self,
        kinematics: Kinematics,
        M: Array,
        Wq: Array,
        Wr: Array,
        step: float,
        eps: float,
        offset: Array | None,
        Ww: Array | None,
    ) -> None:
        nv = kinematics.robot.nv
        extra = 0 if Ww is None else 8
        n_r = 16 + nv + extra
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nv + extra), nv, n_r)
        self.kin, self.step, self.nv = kinematics, float(step), nv
        self.M = M
        self.A = Wq @ M
        self.a = Wq[:, 0].copy()
        self.B = Wr @ M
        self.bc = np.zeros(8) if offset is None else np.asarray(offset, dtype=np.float64)
        self.Ww = Ww
        self.w = float(np.sqrt(2.0 * step * eps))
        self.Ieps = self.w**2 * np.eye(nv)

    def calc(self, data: Any, x: Array, u: Array) -> None:
        nv = self.nv
        q = x[:nv]
        h, J = self.kin.robot.pose_and_jacobian(q)
        Ju = J @ u
        parts = [self.a - self.A @ h, self.bc - self.B @ Ju, self.w * u]
        xnext = q + self.step * u
        if self.Ww is not None:
            uk = -self.M @ Ju
            parts.append(self.Ww @ (uk - x[nv:]))
            xnext = np.concatenate((xnext, uk))
        r = np.concatenate(parts)
        data.xnext = xnext
        data.r = r
        data.cost = 0.5 * float(r @ r)

    def calcDiff(self, data: Any, x: Array, u: Array) -> None:
        nv, nx = self.nv, self.state.nx
        q = x[:nv]
        h, J, dJ = self.kin.pose_jacobian_rate(q, u)
        Ju = J @ u
        rows = [self.a - self.A @ h, self.bc - self.B @ Ju, self.w * u]
        Rx = np.zeros((self.nr, nx))
        Ru = np.zeros((self.nr, nv))
        Rx[:8, :nv] = -self.A @ J
        Rx[8:16, :nv] = -self.B @ dJ
        Ru[8:16] = -self.B @ J
        Ru[16 : 16 + nv] = self.w * np.eye(nv)
        Fx = np.zeros((nx, nx))
        Fx[:nv, :nv] = np.eye(nv)
        Fu = np.zeros((nx, nv))
        Fu[:nv] = self.step * np.eye(nv)
        if self.Ww is not None:
            MJ, MdJ = self.M @ J, self.M @ dJ
            rows.append(self.Ww @ (-MJ @ u - x[nv:]))
            Rx[16 + nv :, :nv] = -self.Ww @ MdJ
            Rx[16 + nv :, nv:] = -self.Ww
            Ru[16 + nv :] = -self.Ww @ MJ
            Fx[nv:, :nv] = -MdJ
            Fu[nv:] = -MJ
        r = np.concatenate(rows)
        data.Lx = Rx.T @ r
        data.Lu = Ru.T @ r
        data.Lxx = Rx.T @ Rx
        data.Lxu = Rx.T @ Ru
        data.Luu = Ru.T @ Ru
        data.Fx = Fx
        data.Fu = Fu

    def createData(self) -> Any:
        return crocoddyl.ActionModelAbstract.createData(self)


class TerminalModel(crocoddyl.ActionModelAbstract):
    r"""The terminal node: ``l_N = e_N' S e_N = (1/2) ||r_N||^2``, ``r_N = Ws e_N``, no control.

    ``Ws = sqrt(2) S^(1/2)``; the other parameters as for :class:`RunningModel`.
    """

    def __init__(self, kinematics: Kinematics, M: Array, Ws: Array, extra: int = 0) -> None:
        nv = kinematics.robot.nv
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nv + extra), 0, 8)
        self.kin = kinematics
        self.A = Ws @ M
        self.a = Ws[:, 0].copy()
        self.nv, self.extra = nv, extra  # extra: the rate law's u_prev, free at the end

    def calc(self, data: Any, x: Array, u: Array | None = None) -> None:
        r = self.a - self.A @ self.kin.robot.pose(x[: self.nv] if self.extra else x)
        data.r = r
        data.cost = 0.5 * float(r @ r)

    def calcDiff(self, data: Any, x: Array, u: Array | None = None) -> None:
        h, J = self.kin.robot.pose_and_jacobian(x[: self.nv] if self.extra else x)
        r = self.a - self.A @ h
        Rx = -self.A @ J
        if self.extra:
            Rx = np.concatenate((Rx, np.zeros((8, self.extra))), axis=1)
        data.Lx = Rx.T @ r
        data.Lxx = Rx.T @ Rx


def problem(
    robot: Robot, tracking: TrackingCost, q0: ArrayLike, eps: float = DEFAULT_EPS
) -> crocoddyl.ShootingProblem:
    """The shooting problem of the module docstring from ``q0`` on the grid of ``tracking``.

    Raises
    ------
    InputError
        If the arm has joints with more than one coordinate (``nq != nv``), or ``eps < 0``.
    """
    check_one_coordinate_joints(robot)
    if not (isinstance(eps, int | float) and np.isfinite(eps) and eps >= 0.0):
        raise InputError(f"eps: expected a number >= 0, got {eps!r}")
    tau = tracking.step
    n = tracking.n_steps
    kin = Kinematics(robot)
    Wq = np.sqrt(2.0 * tau) * _sqrtm_psd(tracking.Q)
    Wr = np.sqrt(2.0 * tau) * _sqrtm_psd(tracking.R)
    Ws = np.sqrt(2.0) * _sqrtm_psd(tracking.S)
    x0 = robot.check_q(q0, "q0")
    if tracking.C is None and tracking.W is None:  # the paper's cost
        running = [RunningModel(kin, tracking.M[k], Wq[k], Wr[k], tau, eps) for k in range(n)]
        terminal = TerminalModel(kin, tracking.M[n], Ws)
        return crocoddyl.ShootingProblem(x0, running, terminal)
    offsets = None if tracking.C is None else (Wr @ tracking.C[..., None])[..., 0]
    Ww = None if tracking.W is None else np.sqrt(2.0 * tau) * _sqrtm_psd(tracking.W) / tau
    running = []
    for k in range(n):
        off = None if offsets is None else offsets[k]
        ww = None if Ww is None else Ww[k]
        running.append(FamilyRunningModel(kin, tracking.M[k], Wq[k], Wr[k], tau, eps, off, ww))
    extra = 0 if Ww is None else 8
    if extra:
        start = np.zeros(8) if tracking.u_start is None else tracking.u_start
        x0 = np.concatenate((x0, start))
    return crocoddyl.ShootingProblem(x0, running, TerminalModel(kin, tracking.M[n], Ws, extra))
