r"""Several closed loops of one arm, start and reference, run side by side: ``simulate`` for many.

``simulate_lockstep(robot, q0, trajectory, controllers, ...)`` returns what
``[simulate(robot, q0, trajectory, c, ...) for c in controllers]`` returns (to rounding, within
1e-12: batched products may round differently), in a fraction of the time, so that tuning and
Table I (five controllers, :mod:`dqlqr.paper`) are quick. Every step of every loop still does
all the work of a control step: the arm's pose and Jacobian, the error, ``N = H8-(h_d) C8 J``,
the pseudo-inverse, the control law and the joint update. What is shared or batched:

- the reference and ``H8-(h_d) C8``, ``H8-(dh_d) C8`` of each step, once for all loops;
- the numpy products of all loops at once (error, ``N``, ``N^T N``, commands, the update);
- LQR gains a chunk of steps at a time;
- the smallest singular value of ``N``, which only goes into the trace: far from singular the
  loop needs to know that ``s_min >= 1.01 threshold`` and ``cond(N) <= 100`` (a Cholesky
  factorisation of ``N^T N - mu I`` with ``mu = max((1.01 threshold)^2, trace(N^T N) / 1e4)``
  succeeds exactly when the smallest eigenvalue exceeds ``mu``), then solves the normal
  equations; the values of ``s_min`` come from one batched SVD per chunk. Near a singularity the
  step takes the controller's own :meth:`~dqlqr.control.Pseudoinverse.solve_svd`, as ``simulate``
  would.

It runs the plain closed loop: revolute chains (``nq == nv``, the robot's lean pose path on),
the library's three controllers with the default pseudo-inverse class, no base drift, no joint
limits or posture term, the reference's sign fixed against the start pose (``simulate``'s
default). Anything else goes to :func:`dqlqr.simulate.simulate` one loop after the other.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.control import (
    _HMC,
    _NORMAL_COND2,
    _ONE,
    Controller,
    FeedforwardController,
    LQRController,
    ProportionalController,
    Pseudoinverse,
    _lapack,
)
from dqlqr.errors import RunError
from dqlqr.lqr import CHUNK
from dqlqr.robot import Robot
from dqlqr.simulate import Trace, limits_report, reference_sign, simulate, time_grid
from dqlqr.trajectory import Trajectory

Array = NDArray[np.float64]

_KINDS = (LQRController, ProportionalController, FeedforwardController)


def runs_in_lockstep(robot: Robot, controllers: Sequence[Controller]) -> bool:
    """Whether :func:`simulate_lockstep` batches these loops (else it runs them one by one)."""
    return robot._fast is not None and all(
        type(c) in _KINDS and type(c.pinv) is Pseudoinverse for c in controllers
    )


def simulate_lockstep(
    robot: Robot,
    q0: ArrayLike,
    trajectory: Trajectory,
    controllers: Sequence[Controller],
    horizon: float,
    step: float,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> list[Trace]:
    """``[simulate(robot, q0, trajectory, c, horizon, step) for c in controllers]``, batched.

    See the module docstring; ``progress(k, N)`` is called every 100 steps.

    Raises
    ------
    RunError
        If a loop produces a non-finite joint velocity (diverged).
    """
    controllers = list(controllers)
    if not runs_in_lockstep(robot, controllers):
        return [
            simulate(robot, q0, trajectory, c, horizon, step, progress=progress)
            for c in controllers
        ]
    t = time_grid(horizon, step)
    n = len(t) - 1
    trajectory.check_covers(horizon)
    for c in controllers:
        c.check_grid(n, step)
    q_start = robot.check_q(q0, "q0")
    h_d, dh_d = trajectory.sample(t)
    # as simulate: a reference starting on the far side of h(q0) is negated
    sign = reference_sign(robot.pose(q_start), h_d[0], dh_d[0])
    if sign < 0:
        h_d, dh_d = -h_d, -dh_d
    loop = _Loop(robot, controllers, q_start, h_d, dh_d, float(step))
    for k in range(n + 1):
        loop.step(k, t)
        if progress is not None and k % 100 == 0:
            progress(k, n)
    loop.finish()
    if progress is not None:
        progress(n, n)
    return loop.traces(t, h_d, trajectory, horizon, sign)


class _Loop:
    """The state of the side-by-side loops and one step of them.

    Per chunk of :data:`CHUNK` steps, everything that depends only on the step is made at once:
    ``H8-(h_d) C8`` (for the error), ``T_k`` with ``N = reshape(h @ T_k) J6`` (``N`` straight
    from the pose and Pinocchio's ``WORLD`` Jacobian ``J6``, as ``H8-(h_d) C8 K(h) J6``), and
    every controller's law written as ``-u = [G_k F_k] [e; h] + f_k``: LQR ``G = R^-1 P``,
    ``f = R^-1 xi``; K ``G = k I``; K+FF ``G = k I`` and ``F = -H8-(dh_d) C8`` (the paper's
    ``h* dh_d``) or ``f = -vec(h_d* dh_d)``.
    """

    def __init__(
        self,
        robot: Robot,
        controllers: list[Controller],
        q0: Array,
        h_d: Array,
        dh_d: Array,
        step: float,
    ) -> None:
        self.robot = robot
        self.controllers = controllers
        self.step_s = step
        self.h_d, self.dh_d = h_d, dh_d
        n1 = h_d.shape[0]
        m = len(controllers)
        nq, nv = robot.nq, robot.nv
        self.q = np.tile(q0, (m, 1))
        # one record per step: q, qdot, h, e, u
        self.cols = np.cumsum([0, nq, nv, 8, 8, 8])
        self.rec = np.empty((m, n1, int(self.cols[-1])))
        self.smin = np.empty((m, n1))
        self.h = np.empty((m, 8))
        self.J6 = np.empty((m, 6, nv))
        chunk = min(CHUNK, n1)
        self.G = np.empty((m, chunk, nv, nv))  # N^T N of the chunk, for s_min
        self.exact = np.zeros((m, chunk), dtype=bool)  # s_min known already (SVD steps)
        self.block = -1
        fast = robot._fast
        assert fast is not None
        self.fast = fast
        self.jk_blocks = fast.jk.reshape(8, 8, 6)  # K(h) = sum_j h_j jk_blocks[j]
        self.lasts: list[Any] = []
        self.h_prev: list[Any] = []
        for i in range(m):
            fast.forget()
            self.h_prev.append(robot.pose(self.q[i]))
            self.lasts.append(fast._last)
        self.thr2 = np.array([(1.01 * c.pinv.threshold) ** 2 for c in controllers])
        self.eye = np.eye(nv)
        self.lapack = _lapack()

    def _chunk(self, k: int) -> None:
        """The per-step matrices of the chunk holding step ``k`` (class docstring)."""
        block = k // CHUNK
        if block == self.block:
            return
        self.block = block
        sl = slice(block * CHUNK, (block + 1) * CHUNK)
        h_d, dh_d = self.h_d[sl], self.dh_d[sl]
        c = h_d.shape[0]
        hc = (h_d @ _HMC).reshape(c, 8, 8)
        self.hcT = np.ascontiguousarray(hc.transpose(0, 2, 1))
        self.T = (hc[:, None] @ self.jk_blocks).reshape(c, 8, 48)  # T[k, j] = hc_k jk_j
        hf = (dh_d @ _HMC).reshape(c, 8, 8)
        m = len(self.controllers)
        GF = np.zeros((m, c, 8, 16))
        f = np.zeros((m, c, 8))
        for i, ctrl in enumerate(self.controllers):
            if type(ctrl) is LQRController:
                GF[i, :, :, :8] = ctrl.schedule._gains(sl)
                f[i] = ctrl.schedule._ff[sl]
                continue
            GF[i, :, :, :8] = ctrl.k * np.eye(8)  # type: ignore[attr-defined]
            if type(ctrl) is FeedforwardController:
                if ctrl.feedforward == "current":
                    GF[i, :, :, 8:] = -hf
                else:
                    f[i] = -(hf @ h_d[..., None])[..., 0]
        self.GF, self.f = GF, f

    def step(self, k: int, t: Array) -> None:
        robot, fast = self.robot, self.fast
        pin, model, data, fid = robot._pin, robot.model, robot.data, robot.frame_id
        world = fast.world
        h, J6, q = self.h, self.J6, self.q
        m = q.shape[0]
        lasts, h_prev = self.lasts, self.h_prev
        for i in range(m):
            qi = q[i]
            J6[i] = pin.computeFrameJacobian(model, data, qi, fid, world)
            fast._last = lasts[i]
            M = pin.updateFramePlacement(model, data, fid)
            hi: Any = fast.pose_floats(qi.tolist(), pin.SE3ToXYZQUAT(M).tolist())
            lasts[i] = fast._last
            hp = h_prev[i]
            if hi[0] * hp[0] + hi[1] * hp[1] + hi[2] * hp[2] + hi[3] * hp[3] < 0.0:
                hi = tuple(-x for x in hi)  # as simulate: keep h sign-continuous; N follows
            h_prev[i] = hi
            h[i] = hi
        self._chunk(k)
        j = k % CHUNK
        e = _ONE - h @ self.hcT[j]  # Eq. (4)
        N = (h @ self.T[j]).reshape(m, 8, 6) @ J6
        b = (self.GF[:, j] @ np.concatenate((e, h), axis=1)[..., None])[..., 0] + self.f[:, j]
        Nt = N.transpose(0, 2, 1)
        G = Nt @ N
        self.G[:, j] = G
        rhs = (Nt @ b[..., None])[..., 0]
        mu = np.maximum(self.thr2, G.trace(axis1=1, axis2=2) * (1.0 / _NORMAL_COND2))
        shifted = G - mu[:, None, None] * self.eye
        qdot = np.empty((m, G.shape[1]))
        potrf, posv = self.lapack.dpotrf, self.lapack.dposv
        exact = self.exact
        for i in range(m):
            info = potrf(shifted[i], overwrite_a=1)[1]
            if info == 0:
                x_i, info = posv(G[i], rhs[i])[1:]
            if info == 0:
                qdot[i] = x_i
                exact[i, j] = False
            else:
                qdot[i], self.smin[i, k] = self.controllers[i].pinv.solve_svd(N[i], b[i])
                exact[i, j] = True
        if not np.isfinite(qdot).all():
            i = int(np.flatnonzero(~np.isfinite(qdot).all(axis=1))[0])
            raise RunError(
                f"the closed loop of controller {self.controllers[i].kind!r} diverged at "
                f"t = {t[k]:g} s (non-finite joint velocity); check the weights, the step, and "
                "the start configuration"
            )
        self.rec[:, k] = np.concatenate((q, qdot, h, e, -b), axis=1)
        if j == self.G.shape[1] - 1 or k == self.rec.shape[1] - 1:
            self._smin_chunk(k)
        self.q = q + qdot * self.step_s  # pin.integrate on a revolute chain: plain addition

    def _smin_chunk(self, k: int) -> None:
        """Fill ``s_min`` for the chunk ending at step ``k``: batched eigenvalues of ``N^T N``."""
        j = k % CHUNK
        lo = k - j
        lam = np.linalg.eigvalsh(self.G[:, : j + 1])[..., 0]
        s = np.sqrt(np.maximum(lam, 0.0))
        self.smin[:, lo : k + 1] = np.where(self.exact[:, : j + 1], self.smin[:, lo : k + 1], s)

    def finish(self) -> None:
        """Split the records into the trace's fields."""
        c = self.cols
        self.qs, self.qdots, self.hs, self.es, self.us = (
            np.ascontiguousarray(self.rec[..., c[i] : c[i + 1]]) for i in range(5)
        )
        del self.rec

    def traces(
        self, t: Array, h_d: Array, trajectory: Trajectory, horizon: float, sign: float
    ) -> list[Trace]:
        from dqlqr.metrics import metrics

        out = []
        for i, c in enumerate(self.controllers):
            meta = {
                "robot": self.robot.spec(),
                "controller": c.describe(),
                "trajectory": trajectory.describe(),
                "disturbance": None,
                "step": self.step_s,
                "horizon": float(horizon),
                "reference_sign": sign,
                "posture": None,
                "limits": limits_report(
                    self.robot, None, np.zeros(t.size, dtype=np.int8), self.qdots[i]
                ),
            }
            trace = Trace(
                t,
                self.qs[i],
                self.qdots[i],
                self.hs[i],
                h_d,
                self.es[i],
                self.us[i],
                self.smin[i],
                meta,
            )
            trace.meta["metrics"] = metrics(trace)
            out.append(trace)
        return out
