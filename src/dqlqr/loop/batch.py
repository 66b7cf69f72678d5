r"""The closed loop, for one run or many: ``m`` runs of one robot on one grid, side by side.

A single run is a batch of one (:func:`simulate`). On the grid ``t_k = k step``, ``k = 0..N``,
every step of every run does the whole control step:

    ``q_k`` measured by the plant -> ``h_k = h_b(t_k) FK(q_k)``, ``J_k`` (one Pinocchio call per
    run, :meth:`dqlqr.robot.Robot.pose_and_jacobian_many`) -> ``e_k = 1 - h_k* h_d(t_k)``,
    ``N_k = H8-(h_d) C8 J_k`` -> the run's law ``-u_k = G_k e_k + F_k h_k + f_k``
    (:class:`dqlqr.control.AffineLaw`, a chunk of steps at a time) -> ``qdot_k = N_k^+ (-u_k)``
    (batched, :class:`dqlqr.control.BatchPseudoinverse`) -> posture term -> the constraint
    stage (:class:`dqlqr.constraints.ConstraintStage`: joint limits and obstacles) -> the
    plant follows ``qdot_k`` over ``[t_k, t_{k+1})`` (:mod:`dqlqr.loop.plant`; the paper's
    kinematic arm: ``q_{k+1} = integrate(q_k, qdot_k step)``).

``h_b`` is the base pose of a drifting base (:class:`dqlqr.disturbance.BaseDrift`), the identity
without one; the Jacobian is then ``H8+(h_b) J``. The row ``k = N`` records the state reached and
the command computed there. A posture term (:class:`dqlqr.posture.NullspacePosture`), joint
limits (:class:`dqlqr.limits.JointLimits`) and obstacles (:mod:`dqlqr.constraints`) are
options, off in the paper's experiment; the trace
records the ``qdot`` the joints really followed, ``u`` stays the controller's command.

Signs (:mod:`dqlqr.sign`): each run's reference is negated when it starts on the far side of that
run's ``h(q_0)`` (``align_reference``), and each pose is taken on the side of the run's previous
one, the chain product deciding the first.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr import rows, sign
from dqlqr.constraints import ConstraintStage, Obstacle, check_start
from dqlqr.control import AffineLaw, BatchPseudoinverse, Controller, Pseudoinverse
from dqlqr.disturbance import BaseDrift
from dqlqr.dualquat import HMC, ONE
from dqlqr.errors import InputError, RunError
from dqlqr.grid import CHUNK, time_grid
from dqlqr.limits import JointLimits, count_flags
from dqlqr.loop.plant import KinematicPlant, Plant
from dqlqr.loop.trace import Trace
from dqlqr.planner import single_blas_thread
from dqlqr.posture import NullspacePosture
from dqlqr.robot import Robot
from dqlqr.trajectory import Trajectory

Array = NDArray[np.float64]


def simulate(
    robot: Robot,
    q0: ArrayLike,
    trajectory: Trajectory,
    controller: Controller,
    horizon: float,
    step: float,
    **options: Any,
) -> Trace:
    """One closed-loop run: :func:`simulate_many` with a batch of one.

    ``options`` are :func:`simulate_many`'s (``disturbance``, ``progress``, ``limits``,
    ``obstacles``, ``posture``, ``align_reference``, ``plant``).

    Raises
    ------
    InputError
        If ``q0`` is outside the position limits being enforced.
    RunError
        If the run produces a non-finite state (diverged).
    """
    result = simulate_many(robot, q0, trajectory, [controller], horizon, step, **options)[0]
    assert isinstance(result, Trace)  # errors="raise": a failed run raised
    return result


def simulate_many(
    robot: Robot,
    q0: ArrayLike,
    trajectory: Trajectory,
    controllers: Sequence[Controller],
    horizon: float,
    step: float,
    *,
    disturbance: BaseDrift | None = None,
    progress: Callable[[int, int], None] | None = None,
    limits: JointLimits | None = None,
    obstacles: Sequence[Obstacle] = (),
    posture: NullspacePosture | None = None,
    align_reference: bool = True,
    plant: Plant | None = None,
    errors: str = "raise",
    u_start: ArrayLike | None = None,
) -> list[Any]:
    """``m`` closed-loop runs of one robot on one grid, run side by side (module docstring).

    Run ``i`` is ``controllers[i]`` from ``q0[i]``; every result equals the same run done alone
    (to rounding: a batched product may round differently, within 1e-12).

    Parameters
    ----------
    robot, q0
        The arm, and one start configuration (nq,) for every run or one per run (m, nq).
    trajectory
        The reference ``h_d(t)``; must cover ``[0, horizon]``.
    controllers
        One :class:`dqlqr.control.Controller` per run, any mix of kinds and gains (an LQR
        controller's schedule must be on this grid).
    horizon, step
        Seconds; ``step`` must divide ``horizon``.
    disturbance
        The base drift the robot really undergoes (planned for or not, that is the schedule's
        business).
    progress
        Called as ``progress(k, N)`` every 100 steps.
    limits
        Joint limits to enforce (:meth:`dqlqr.limits.JointLimits.from_robot`), or None (the
        paper's simulation has none). How often each engaged goes to ``meta["limits"]`` and
        :attr:`Trace.limit_flags`; with ``method = "qp"`` (and with obstacles) the constraint
        stage of :mod:`dqlqr.constraints` (its report in ``meta["constraints"]``, the distances
        and active rows in the trace's records).
    obstacles
        Planes and spheres (:class:`dqlqr.constraints.Plane`, ...): the avoided ones are rows of
        the constraint stage, every one's distances are recorded.
    posture
        A null-space posture term for redundant arms, or None.
    align_reference
        Negate the reference of a run that starts on the far side of its ``h(q0)``
        (:func:`dqlqr.sign.reference_sign`).
    plant
        What the loop drives (:mod:`dqlqr.loop.plant`); the paper's kinematic arm by default.
    u_start
        The task-space command before the run, ``u_{-1}`` (8,) or one per run (m, 8): the state
        a rate-penalised law starts from (None: zero, from rest). Recorded in
        ``meta["u_start"]`` when given.
    errors
        ``"raise"``: the first run that fails raises its :class:`~dqlqr.errors.RunError`;
        ``"return"``: a failed run's place in the result holds its ``RunError``, the other runs
        complete.

    Returns
    -------
    list
        One :class:`Trace` (or ``RunError``) per run, in the order of ``controllers``.

    Raises
    ------
    InputError
        If an input is malformed or a start is outside the position limits being enforced.
    """
    if errors not in ("raise", "return"):
        raise InputError.about("errors", f"expected 'raise' or 'return', got {errors!r}")
    controllers = list(controllers)
    if not controllers:
        raise InputError.about("controllers", "expected at least one controller")
    t = time_grid(horizon, step)
    trajectory.check_covers(horizon)
    starts = _starts(robot, q0, len(controllers))
    if limits is not None:
        for i, q in enumerate(starts):
            limits.check_start(q, "q0" if len(starts) == 1 else f"q0[{i}]")
    for q in starts:
        check_start(robot, q, list(obstacles))
    if posture is not None:
        posture.check_step(step)
    failed: list[RunError | None] = [None] * len(controllers)
    for i, c in enumerate(controllers):
        try:
            c.check_grid(len(t) - 1, step)
        except RunError as exc:
            if errors == "raise":
                raise
            failed[i] = exc
    h_base = disturbance.pose(t) if disturbance is not None and not disturbance.is_zero else None
    stage = None
    if limits is not None or obstacles:
        stage = ConstraintStage(robot, limits, list(obstacles), len(controllers), t.size, step)
    loop = _Loop(robot, controllers, trajectory, t, h_base, stage, posture, plant, failed)
    if u_start is not None:
        u0 = np.asarray(u_start, dtype=np.float64)
        if u0.shape not in ((8,), (len(controllers), 8)) or not np.all(np.isfinite(u0)):
            raise InputError.about(
                "u_start", f"expected 8 finite numbers or one row per run, got shape {u0.shape}"
            )
        loop.u_start[:] = u0
    loop.start(starts, align_reference)
    n = len(t) - 1
    # small matrices: one BLAS thread (a thread hand-off costs more than the arithmetic, and
    # parallel workers would oversubscribe the cores)
    with single_blas_thread():
        for k in range(n + 1):
            loop.step(k)
            if errors == "raise" and loop.first_failure is not None:
                raise loop.first_failure
            if progress is not None and k % 100 == 0:
                progress(k, n)
    if progress is not None:
        progress(n, n)
    extra = {
        "trajectory": trajectory.describe(),
        "disturbance": disturbance.describe() if disturbance is not None else None,
        "step": float(step),
        "horizon": float(horizon),
        "posture": posture.describe() if posture is not None else None,
    }
    return loop.results(extra, u_start is not None)


def _starts(robot: Robot, q0: ArrayLike, m: int) -> Array:
    """The start configurations (m, nq): one for every run, or one per run."""
    arr = np.asarray(q0, dtype=np.float64) if not isinstance(q0, np.ndarray) else q0
    if arr.ndim == 2:
        if arr.shape[0] != m:
            raise InputError.about(
                "q0",
                f"expected one start per run ({m}, {robot.nq}) or one for all "
                f"({robot.nq},), got shape {arr.shape}",
            )
        return np.array([robot.check_q(q, f"q0[{i}]") for i, q in enumerate(arr)])
    return np.tile(robot.check_q(q0, "q0"), (m, 1))


def _is_affine(controller: Controller) -> bool:
    """Whether the loop may run ``controller`` through its :meth:`~Controller.law`: it has one,
    and no subclass overrides :meth:`~Controller.task_command` below it (the override wins)."""
    cls = type(controller)
    if cls.law is Controller.law:
        return False
    law_at = next(k for k in cls.__mro__ if "law" in k.__dict__)
    task_at = next(k for k in cls.__mro__ if "task_command" in k.__dict__)
    return task_at is Controller or issubclass(law_at, task_at)


#: The loop builds the per-step matrices (reference, laws) of about this many run-steps at a
#: time, and of at least ``_MIN_CHUNK`` steps: its memory stays bounded, not proportional to the
#: horizon, and each run's law is asked for once per chunk.
_CHUNK_RUN_STEPS = CHUNK


_MIN_CHUNK = 64

_ADD = np.add.reduce  # ndarray.sum without its Python wrapper


class Step(NamedTuple):
    """One run's control step (:func:`run_step`): error, pose, Jacobian, ``N``, ``b = -u``,
    joint velocity, smallest singular value of ``N``, and the pose without the base."""

    e: Array
    h: Array
    J: Array
    N: Array
    b: Array
    qdot: Array
    sigma_min: float
    fk: Array


def _faulted(shape: tuple[int, ...]) -> Array:
    """A zero array whose memory pages are all faulted in now, at once.

    The records grow by a few pages a step (74 kB a step for 256 runs of a 6-joint arm), and
    a page touched for the first time in the middle of the loop costs a page fault there: about
    10% of a batch of 256 runs' time on a VM (``benchmarks/bench_batch.py``). Faulted in one
    pass (numpy's large arrays get transparent huge pages where the kernel offers them), they
    cost a fraction of that.
    """
    a = np.empty(shape)
    a.fill(0.0)
    return a


class _Loop:
    """The state of ``m`` runs of the closed loop and one step of all of them.

    Per chunk of steps, everything that depends on the step only is made at once, for every run:
    ``H8-(h_d) C8`` (for the error and ``N``) and each run's law as ``-u = [G F] [e; h] + f``.
    A run that fails (diverges) is marked and frozen (its joints stop); the others go on.
    """

    def __init__(
        self,
        robot: Robot,
        controllers: list[Controller],
        trajectory: Trajectory,
        t: Array,
        h_base: Array | None,
        constraints: ConstraintStage | None,
        posture: NullspacePosture | None,
        plant: Plant | None,
        failed: list[RunError | None],
    ) -> None:
        self.robot, self.controllers, self.t = robot, controllers, t
        self.step_s = float(t[1] - t[0])
        self.h_base, self.constraints, self.posture = h_base, constraints, posture
        self.limits = constraints.limits if constraints is not None else None
        self.plant = plant if plant is not None else KinematicPlant()
        self.failed = failed
        self.first_failure: RunError | None = next((f for f in failed if f is not None), None)
        self.h_d, self.dh_d = trajectory.sample(t)
        m, n1 = len(controllers), t.size
        # a batch of one takes the single-system calls a real-time loop makes (the same numbers
        # to rounding, 1e-12, and without the batched calls' fixed cost); two runs and more, the
        # batched ones, each row the same bits whatever its batch mates
        self.single = len(controllers) == 1
        self.pinv = None if self.single else BatchPseudoinverse([c.pinv for c in controllers])
        self.laws = [_is_affine(c) for c in controllers]
        self.custom = [i for i, affine in enumerate(self.laws) if not affine]
        self.chunk = min(n1, max(_MIN_CHUNK, _CHUNK_RUN_STEPS // m))
        self.block = -1
        nq, nv = robot.nq, robot.nv
        # step-major, so that a step's rows of all runs are written at once; a run's trace views
        # its column
        self.q_rec = _faulted((n1, m, nq))
        self.qdot_rec = _faulted((n1, m, nv))
        self.h_rec, self.e_rec, self.u_rec = (_faulted((n1, m, 8)) for _ in range(3))
        self.smin_rec = _faulted((n1, m))
        #: The task-space command before the run, ``u_{-1}`` (m, 8): zero, from rest.
        self.u_start = np.zeros((m, 8))
        self.uarm_rec = _faulted((n1, m, 8))  # -N qdot: what the arm realised, for the cost
        self.buffers: dict[tuple[str, tuple[int, ...]], Array] = {}
        self.flags = np.zeros((m, n1), dtype=np.int8)
        self.alive = np.array([f is None for f in failed])
        self.any_failed = not self.alive.all()

    def start(self, q0: Array, align_reference: bool) -> None:
        """Start poses by the chain product's sign, and each run's reference sign."""
        self.plant.start(self.robot, q0, self.step_s, self.t.size - 1)
        self.fk_prev = self.robot.pose_and_jacobian_many(q0)[0]  # the chain product's sign
        h0 = self.fk_prev if self.h_base is None else dq.mul(self.h_base[0], self.fk_prev)
        m = q0.shape[0]
        self.sign = (
            sign.reference_sign(h0, self.h_d[0], self.dh_d[0]) if align_reference else np.ones(m)
        )
        self.sign_e = self.sign[:, None]
        self.sign_N = self.sign[:, None, None]
        self.sign0 = float(self.sign[0])
        if self.single:
            self.fk_prev = self.fk_prev[0]

    def _chunk(self, k: int) -> None:
        """The per-step matrices of the chunk holding step ``k`` (class docstring)."""
        block = k // self.chunk
        if block == self.block:
            return
        self.block = block
        sl = slice(block * self.chunk, (block + 1) * self.chunk)
        h_d, dh_d = self.h_d[sl], self.dh_d[sl]
        c = h_d.shape[0]
        self.hc = (h_d @ HMC).reshape(c, 8, 8)
        self.hcT = np.ascontiguousarray(self.hc.transpose(0, 2, 1))
        m = len(self.controllers)
        signed = {1.0: (h_d, dh_d), -1.0: (-h_d, -dh_d)}
        laws: list[AffineLaw] = []
        for i, ctrl in enumerate(self.controllers):
            if self.laws[i]:
                law = ctrl.law(sl, *signed[float(self.sign[i])])
                assert law is not None  # _is_affine
                laws.append(law)
        with_u = any(law.U is not None for law in laws)  # a law with state: [G F U]
        with_f = with_u or any(law.F is not None for law in laws)
        # step-major, so that one step's laws of all runs are contiguous
        full = len(laws) == m and (not with_f or all(law.F is not None for law in laws))
        full = full and (not with_u or all(law.U is not None for law in laws))
        GF = self._buffer("GF", (c, m, 8, 24 if with_u else 16 if with_f else 8), full)
        f = self._buffer("f", (c, m, 8), full)
        for i, law in zip((i for i in range(m) if self.laws[i]), laws, strict=True):
            GF[:, i, :, :8] = law.G
            if law.F is not None:
                GF[:, i, :, 8:16] = law.F
            if law.U is not None:
                GF[:, i, :, 16:] = law.U
            f[:, i] = law.f
        self.GF, self.f, self.with_f, self.with_u = GF, f, with_f, with_u

    def _buffer(self, name: str, shape: tuple[int, ...], full: bool) -> Array:
        """The array ``name`` of ``shape`` for a chunk, the same memory from chunk to chunk (its
        pages faulted in once); zeros unless ``full`` (every entry is about to be written)."""
        a = self.buffers.get((name, shape))
        if a is None:
            a = self.buffers[name, shape] = _faulted(shape)
        elif not full:
            a.fill(0.0)
        return a

    def step(self, k: int) -> None:
        robot = self.robot
        q = self.plant.measured()
        if k // self.chunk != self.block:
            self._chunk(k)
        j = k % self.chunk
        # each pose on the side of the previous one; the chain product decided the first
        if self.single:
            e, h, J, N, b, qdot, smin = self._one(k, j, q[0])
        else:
            e, h, J, N, b, qdot, smin = self._many(k, j, q)
        if not math.isfinite(_ADD(qdot, axis=None)):  # any NaN or infinity makes it one
            self._fail(k, qdot)
        qdot = joint_stage(
            robot, k, q, qdot, J, N, b, self.posture, self.constraints, self.flags[:, k]
        )
        if self.any_failed:
            qdot[~self.alive] = 0.0  # a failed run stays where it stopped
        self.q_rec[k] = q
        self.qdot_rec[k] = qdot
        self.h_rec[k] = h
        self.e_rec[k] = e
        np.negative(b, out=self.u_rec[k])
        self.smin_rec[k] = smin
        if self.single:
            np.negative(N[0].dot(qdot[0]), out=self.uarm_rec[k, 0])
        else:
            np.negative((N @ qdot[..., None])[..., 0], out=self.uarm_rec[k])
        if k < self.t.size - 1:
            self.plant.apply(qdot, self.step_s)

    def _many(self, k: int, j: int, q: Array) -> tuple[Array, ...]:
        """Step ``k`` (row ``j`` of its chunk) of every run: ``(e, h, J, N, b = -u, qdot,
        s_min)``, the runs as rows."""
        s = self.sign
        h, J = self.robot.pose_and_jacobian_many(q, side_of=self.fk_prev)
        self.fk_prev = h
        if self.h_base is not None:
            h = dq.mul(self.h_base[k], h)
            J = dq.hplus(self.h_base[k]) @ J
        # Eq. (4): e = 1 - h* (s h_d)
        e = ONE - self.sign_e * rows.matmul(h, self.hcT[j])
        if self.with_u:  # the law's state: each run's last command, u_{-1} before the run
            x = np.concatenate((e, h, self.u_prev(k)), axis=1)
        else:
            x = np.concatenate((e, h), axis=1) if self.with_f else e
        b = (self.GF[j] @ x[..., None])[..., 0] + self.f[j]  # -u
        for i in self.custom:
            si = s[i]
            u_i = self.controllers[i].task_command(
                k, e[i], h[i], si * self.h_d[k], si * self.dh_d[k]
            )
            b[i] = -np.asarray(u_i, dtype=np.float64)
        N = self.sign_N * (self.hc[j] @ J)  # N = H8-(s h_d) C8 J
        assert self.pinv is not None
        qdot, smin = self.pinv.solve(N, b)
        return e, h, J, N, b, qdot, smin

    def _one(self, k: int, j: int, q: Array) -> tuple[Array, ...]:
        """:meth:`_many` for a batch of one, by :func:`run_step` (the step the live loop runs):
        the same numbers to rounding (1e-12), without the batched calls' fixed cost. Arrays of
        one row."""
        s = self.sign0
        task = None
        if self.custom:
            ctrl, h_d, dh_d = self.controllers[0], s * self.h_d[k], s * self.dh_d[k]
            task = lambda e, h: ctrl.task_command(k, e, h, h_d, dh_d)  # noqa: E731
        r = run_step(
            self.robot,
            self.controllers[0].pinv,
            q,
            self.fk_prev,
            self.hc[j],
            s,
            self.GF[j, 0],
            self.f[j, 0],
            None if self.h_base is None else self.h_base[k],
            task,
            self.u_prev(k)[0] if self.with_u else None,
        )
        self.fk_prev = r.fk
        return (
            r.e[None],
            r.h[None],
            r.J[None],
            r.N[None],
            r.b[None],
            r.qdot[None],
            np.array([r.sigma_min]),
        )

    def u_prev(self, k: int) -> Array:
        """Each run's command before step ``k`` (m, 8): the record of step ``k - 1``, the
        command before the run (:attr:`u_start`, zero from rest) at ``k = 0``."""
        return self.u_rec[k - 1] if k > 0 else self.u_start

    def _fail(self, k: int, qdot: Array) -> None:
        """Mark the runs whose joint velocity is not finite as failed (diverged)."""
        bad = ~np.isfinite(qdot).all(axis=1) & self.alive
        self.any_failed = True
        for i in np.flatnonzero(bad):
            exc = RunError(
                f"the closed loop diverged at t = {self.t[k]:g} s (non-finite joint velocity); "
                "check the weights, the step, and the start configuration"
            )
            self.failed[i] = exc
            self.alive[i] = False
            if self.first_failure is None:
                self.first_failure = exc
            qdot[i] = 0.0

    def results(self, extra: dict[str, Any], record_start: bool = False) -> list[Any]:
        """One :class:`Trace` per run, or its ``RunError``."""
        from dqlqr.metrics import metrics

        records = self.plant.records()
        # the final sample's command is never applied: it takes no step, and so flags none
        # (the reports count the K steps; counting the trace's flags gives the same numbers)
        self.flags[:, -1] = 0
        if self.constraints is not None:
            self.constraints.finish(self.q_rec, self.qdot_rec, self.flags)
        out: list[Any] = []
        for i, c in enumerate(self.controllers):
            failure = self.failed[i]
            if failure is not None:
                out.append(failure)
                continue
            s = float(self.sign[i])
            meta = {
                "robot": self.robot.spec(),
                "controller": c.describe(),
                **extra,
                "reference_sign": s,
                "plant": self.plant.describe(run=i),
                "limits": limits_report(
                    self.robot, self.limits, self.flags[i], self.qdot_rec[:, i]
                ),
                "constraints": None
                if self.constraints is None
                else self.constraints.report(i, self.flags[i]),
            }
            if record_start:
                meta["u_start"] = [float(x) for x in self.u_start[i]]
            trace = Trace(
                self.t,
                self.q_rec[:, i],
                self.qdot_rec[:, i],
                self.h_rec[:, i],
                self.h_d * s,
                self.e_rec[:, i],
                self.u_rec[:, i],
                self.smin_rec[:, i],
                meta,
                limit_flags=self.flags[i],
                records={
                    **{name: a[i] for name, a in records.items()},
                    **(self.constraints.records(i) if self.constraints is not None else {}),
                },
                u_arm=self.uarm_rec[:, i],
            )
            trace.meta["metrics"] = metrics(trace)
            out.append(trace)
        return out


def run_step(
    robot: Robot,
    pinv: Pseudoinverse,
    q: Array,
    side_of: Array | None,
    hc: Array,
    s: float,
    GF: Array,
    f: Array,
    h_base: Array | None = None,
    task: Callable[[Array, Array], Array] | None = None,
    u_prev: Array | None = None,
) -> Step:
    r"""One run's control step from its measured ``q``: the step of the offline loop's batch of
    one and of the live loop (:mod:`dqlqr.live`), which differ only in where the reference and
    the law at the step's time come from (a grid row, or the time itself).

    .. math::

        h = h_b\,\mathrm{FK}(q), \quad J = H_8^+(h_b) J(q), \quad
        e = 1 - h^* (s h_d) \;\text{(Eq. (4))}, \quad N = s H_8^-(h_d) C_8 J, \quad
        -u = G e + F h + f, \quad \dot q = N^+ (-u) \;\text{(Eq. (14))}.

    Parameters
    ----------
    robot, pinv
        The arm and the pseudo-inverse of ``N`` (:class:`dqlqr.control.Pseudoinverse`).
    q, side_of
        The measured joint positions (nq,) and the previous pose (8,), whose side the pose is
        taken on (None: the chain product decides).
    hc, s
        ``H8-(h_d) C8`` (8, 8) of the reference at the step's time and the run's reference sign.
    GF, f
        The law's ``[G F]`` (8, 8), or (8, 16) with a pose feedback ``F``, or ``[G F U]``
        (8, 24) with a term ``U u_{k-1}`` of the previous command (the rate law), and ``f`` (8,).
    h_base
        The base pose ``h_b`` at the step's time, or None (a fixed base).
    task
        For a law that is not affine: ``u = task(e, h)`` replaces ``GF``, ``f``.
    u_prev
        The previous command ``u_{k-1}`` (8,), for a ``GF`` of 24 columns.

    Returns
    -------
    Step
        ``b = -u``; ``h`` is the pose with the base, ``h_b FK(q)``, ``fk`` without it (the next
        step's ``side_of``).
    """
    fk, J = robot.pose_and_jacobian(q, side_of=side_of)
    h = fk
    if h_base is not None:
        h = dq.mul(h_base, h)
        J = dq.hplus(h_base).dot(J)
    # Eq. (4): e = 1 - h* (s h_d); s = 1 (a live loop's hc is signed already) skips the
    # product, which has the same bits
    e = ONE - hc.dot(h) if s == 1.0 else ONE - s * hc.dot(h)
    if task is not None:
        b = -np.asarray(task(e, h), dtype=np.float64)
    else:
        width = GF.shape[1]
        if width == 24:
            if u_prev is None:
                raise InputError.about(
                    "u_prev", "a law with a term U u_(k-1) needs the last command"
                )
            x = np.concatenate((e, h, u_prev))
        else:
            x = np.concatenate((e, h)) if width == 16 else e
        b = GF.dot(x) + f  # -u
    N = hc.dot(J) if s == 1.0 else s * hc.dot(J)  # N = H8-(s h_d) C8 J
    qdot, smin = pinv.solve(N, b)
    return Step(e, h, J, N, b, qdot, smin, fk)


def joint_stage(
    robot: Robot,
    k: int,
    q: Array,
    qdot: Array,
    J: Array,
    N: Array,
    b: Array,
    posture: NullspacePosture | None,
    constraints: ConstraintStage | None,
    flags: NDArray[np.int8],
) -> Array:
    """What follows the pseudo-inverse in a step, before the plant, for ``m`` runs (rows): the
    null-space posture term, then the constraint stage (limits and obstacles,
    :class:`dqlqr.constraints.ConstraintStage`, at its record row ``k``; ``flags (m,)`` gets
    each run's bits). The offline loop's and the live loop's (a batch of one); ``qdot (m, nv)``.
    """
    terms = None
    if posture is not None:
        terms = np.array([posture.velocity(robot, q[i], J[i]) for i in range(q.shape[0])])
        qdot = qdot + terms
    if constraints is not None:  # a solved step keeps the posture term in its objective
        qdot = constraints.apply(k, q, qdot, N, b, flags, terms)
    return qdot


def limits_report(
    robot: Robot, limits: JointLimits | None, flags: NDArray[np.int8], qdot: Array
) -> dict[str, Any]:
    """``meta["limits"]``: what was enforced, how often it engaged, and how often the joint
    speeds were above the URDF's velocity limits (of interest when nothing was enforced)."""
    vmax = robot.velocity_limits
    vmax = np.where(np.isfinite(vmax) & (vmax > 0), vmax, np.inf)
    over = np.any(np.abs(qdot[:-1]) > vmax * (1.0 + 1e-9), axis=1)
    return {
        "enforced": limits is not None,
        **(limits.describe() if limits is not None else {}),
        **count_flags(flags[:-1]),
        "steps_over_urdf_velocity_limits": int(np.count_nonzero(over)),
    }
