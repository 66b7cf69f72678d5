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
    _NORMAL_COND2,
    _ONE,
    Controller,
    FeedforwardController,
    LQRController,
    ProportionalController,
    Pseudoinverse,
    _lapack,
    hminus_c8,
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

    The loops are kept in the order LQR, K, K+FF (``order``), so that each controller kind
    is a slice of the batch.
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
        kinds = [_KINDS.index(type(c)) for c in controllers]
        self.order = sorted(range(len(controllers)), key=lambda i: kinds[i])
        ctrls = [controllers[i] for i in self.order]
        self.robot = robot
        self.controllers = ctrls
        self.step_s = step
        self.h_d, self.dh_d = h_d, dh_d
        n1 = h_d.shape[0]
        m = len(ctrls)
        nv = robot.nv
        self.q = np.tile(q0, (m, 1))
        self.qs = np.empty((m, n1, robot.nq))
        self.qdots = np.empty((m, n1, nv))
        self.hs = np.empty((m, n1, 8))
        self.es = np.empty((m, n1, 8))
        self.us = np.empty((m, n1, 8))
        self.smin = np.empty((m, n1))
        self.h = np.empty((m, 8))
        self.J6 = np.empty((m, 6, nv))
        n_lqr = sum(type(c) is LQRController for c in ctrls)
        n_prop = sum(type(c) is ProportionalController for c in ctrls)
        self.lqr = slice(0, n_lqr)
        self.prop = slice(n_lqr, n_lqr + n_prop)
        self.kff = slice(n_lqr + n_prop, m)
        self.n_lqr, self.n_prop, self.n_kff = n_lqr, n_prop, m - n_lqr - n_prop
        self.k_prop = np.array([[c.k] for c in ctrls[self.prop]])  # type: ignore[attr-defined]
        self.k_kff = np.array([[c.k] for c in ctrls[self.kff]])  # type: ignore[attr-defined]
        self.kff_desired = [
            i
            for i, c in enumerate(ctrls[self.kff])
            if c.feedforward != "current"  # type: ignore[attr-defined]
        ]
        self.schedules = [c.schedule for c in ctrls[self.lqr]]  # type: ignore[attr-defined]
        self.block = -1
        self.gains = np.empty((n_lqr, 0, 8, 8))
        self.ffs = np.empty((n_lqr, 0, 8))
        chunk = min(CHUNK, n1)
        self.G = np.empty((m, chunk, nv, nv))  # N^T N of the chunk, for s_min
        self.exact = np.zeros((m, chunk), dtype=bool)  # s_min known already (SVD steps)
        fast = robot._fast
        assert fast is not None
        self.fast = fast
        self.lasts: list[Any] = []
        self.h_prev: list[Any] = []
        for i in range(m):
            fast.forget()
            self.h_prev.append(robot.pose(self.q[i]))
            self.lasts.append(fast._last)
        self.thr2 = np.array([(1.01 * c.pinv.threshold) ** 2 for c in ctrls])
        self.eye = np.eye(nv)
        self.lapack = _lapack()

    def _gain_block(self, k: int) -> None:
        block = k // CHUNK
        if block != self.block:
            sl = slice(block * CHUNK, (block + 1) * CHUNK)
            self.gains = np.stack([s._gains(sl) for s in self.schedules])
            self.ffs = np.stack([s._ff[sl] for s in self.schedules])
            self.block = block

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
                hi = tuple(-x for x in hi)  # as simulate: keep h sign-continuous; J = K(h) J6
            h_prev[i] = hi
            h[i] = hi
        J = (h @ fast.jk).reshape(m, 8, 6) @ J6
        h_dk = self.h_d[k]
        hc = hminus_c8(h_dk)
        e = _ONE - h @ hc.T
        u = np.empty((m, 8))
        j = k % CHUNK
        if self.n_lqr:
            self._gain_block(k)
            u[self.lqr] = -((self.gains[:, j] @ e[self.lqr, :, None])[..., 0] + self.ffs[:, j])
        if self.n_prop:
            u[self.prop] = -self.k_prop * e[self.prop]
        if self.n_kff:
            x = h[self.kff].copy()
            if self.kff_desired:
                x[self.kff_desired] = h_dk
            u[self.kff] = x @ hminus_c8(self.dh_d[k]).T - self.k_kff * e[self.kff]
        N = hc @ J
        Nt = N.transpose(0, 2, 1)
        G = Nt @ N
        self.G[:, j] = G
        rhs = (Nt @ -u[..., None])[..., 0]
        mu = np.maximum(self.thr2, G.trace(axis1=1, axis2=2) * (1.0 / _NORMAL_COND2))
        shifted = G - mu[:, None, None] * self.eye
        qdot = np.empty((m, G.shape[1]))
        potrf, posv = self.lapack.dpotrf, self.lapack.dposv
        exact = self.exact
        for i in range(m):
            info = potrf(shifted[i])[1]
            if info == 0:
                x_i, info = posv(G[i], rhs[i])[1:]
            if info == 0:
                qdot[i] = x_i
                exact[i, j] = False
            else:
                qdot[i], self.smin[i, k] = self.controllers[i].pinv.solve_svd(N[i], -u[i])
                exact[i, j] = True
        if not np.isfinite(qdot).all():
            i = int(np.flatnonzero(~np.isfinite(qdot).all(axis=1))[0])
            raise RunError(
                f"the closed loop of controller {self.controllers[i].kind!r} diverged at "
                f"t = {t[k]:g} s (non-finite joint velocity); check the weights, the step, and "
                "the start configuration"
            )
        self.qs[:, k] = q
        self.qdots[:, k] = qdot
        self.hs[:, k] = h
        self.es[:, k] = e
        self.us[:, k] = u
        if j == self.G.shape[1] - 1 or k == self.qs.shape[1] - 1:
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
        """Put the loops back in the order of the controllers given."""
        back = np.argsort(self.order)
        for name in ("qs", "qdots", "hs", "es", "us", "smin"):
            setattr(self, name, getattr(self, name)[back])
        self.controllers = [self.controllers[i] for i in back]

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
