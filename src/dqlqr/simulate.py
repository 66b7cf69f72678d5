r"""The closed loop: a kinematic robot driven by a task-space controller, recorded as a Trace.

On the grid ``t_k = k step``, ``k = 0..N``:

    ``h_k = h_b(t_k) FK(q_k)``, ``(qdot_k, u_k) = controller(h_k, J_k, h_d(t_k), dh_d(t_k))``,
    ``q_{k+1} = integrate(q_k, qdot_k step)``

(the joints follow their velocity command exactly: the paper's kinematic simulation, forward
Euler for arms with ``nq == nv``). ``h_b`` is the base pose of a drifting base
(:class:`dqlqr.disturbance.BaseDrift`), the identity without one; the Jacobian is then
``H8+(h_b) J``. The row ``k = N`` records the state reached and the command computed there.

Options, all off in the paper's experiment:

- a null-space posture term is added to ``qdot`` (:class:`dqlqr.posture.NullspacePosture`),
  then joint limits cut it (:class:`dqlqr.limits.JointLimits`); the trace records the
  ``qdot`` the joints really followed, ``u`` stays the controller's task-space command.

Two sign rules, because ``e = 1 - h* h_d`` differs for ``h`` and ``-h`` (and ``h_d``, ``-h_d``):

- **The reference's sign is fixed against the start pose.** If ``h(q_0) . h_d(0) < 0``
  (rotation parts, beyond ``1e-9``) the whole reference is negated, ``h_d, dh_d -> -h_d,
  -dh_d``: the same poses, and the schedule's ``A`` and ``c`` do not change (they depend on
  ``h_d* dh_d``), but the controller now turns the short way. At a tie (``|h(q_0) . h_d(0)|
  <= 1e-9``: the start exactly 180 degrees away, as in the paper) both ways are equally long
  and the side the reference moves onto decides (``h(q_0) . dh_d(0)``; the paper's reference
  passes that test as given). So a reference and its negation give the same motion.
  ``align_reference=False`` keeps the reference as given.
- **The pose stays sign-continuous.** Should ``h_k . h_{k-1} < 0`` (a continuous joint whose
  ``(cos, sin)`` angle wraps at pi flips the adapter's sign), ``h_k`` and ``J_k`` are negated.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.control import Controller
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import InputError, RunError
from dqlqr.files import atomic_write
from dqlqr.limits import JointLimits, count_flags
from dqlqr.lqr import check_steps
from dqlqr.posture import NullspacePosture
from dqlqr.robot import Robot
from dqlqr.trajectory import Trajectory

Array = NDArray[np.float64]

TRACE_FORMAT = 1
_FIELDS = ("t", "q", "qdot", "h", "h_d", "e", "u", "sigma_min")


def time_grid(horizon: float, step: float) -> Array:
    """The grid ``t_k = k step``, ``k = 0..N``, ``N = round(horizon / step)``.

    ``step`` must divide ``horizon`` (to 1e-9 relative), both finite and positive, in at most
    :data:`dqlqr.lqr.MAX_STEPS` steps.
    """
    for name, v in (("horizon", horizon), ("step", step)):
        if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
            raise InputError(f"{name}: expected a finite number of seconds > 0, got {v!r}")
    check_steps(horizon / step, horizon, step)
    n = round(horizon / step)
    if n < 1 or abs(n * step - horizon) > 1e-9 * max(1.0, horizon):
        raise InputError(
            f"step: {step:g} s does not divide the horizon {horizon:g} s "
            f"(expected horizon / step to be a whole number, got {horizon / step:.6g})"
        )
    return np.arange(n + 1, dtype=np.float64) * float(step)


@dataclass
class Trace:
    """A closed-loop run, one row per grid step ``k = 0..N``.

    Attributes: ``t`` (K,), ``q`` (K, nq), ``qdot`` (K, nv), ``h``, ``h_d``, ``e``, ``u`` (K, 8),
    ``sigma_min`` (K,) (smallest singular value of ``N``; the 6th for arms with more joints),
    ``meta`` (robot, controller,
    trajectory, step, horizon, metrics, limits), and ``limit_flags`` (K,): per step, bit 1
    (:data:`dqlqr.limits.VELOCITY`) when a velocity limit scaled ``qdot``, bit 2
    (:data:`dqlqr.limits.POSITION`) when a joint was stopped at a position limit.
    """

    t: Array
    q: Array
    qdot: Array
    h: Array
    h_d: Array
    e: Array
    u: Array
    sigma_min: Array
    meta: dict[str, Any] = field(default_factory=dict)
    limit_flags: NDArray[np.int8] | None = None

    def __post_init__(self) -> None:
        if self.limit_flags is None:
            self.limit_flags = np.zeros(self.t.shape[0], dtype=np.int8)

    @property
    def step(self) -> float:
        """The grid step in seconds."""
        return float(self.t[1] - self.t[0])

    @property
    def translation(self) -> Array:
        """Tool positions (K, 3) in metres."""
        return dq.translation(self.h)

    @property
    def translation_d(self) -> Array:
        """Desired tool positions (K, 3)."""
        return dq.translation(self.h_d)

    def save(self, path: str | Path) -> None:
        """Write ``.npz`` (arrays plus ``meta`` as JSON) atomically."""
        arrays = {name: getattr(self, name) for name in _FIELDS}
        arrays["limit_flags"] = np.asarray(self.limit_flags, dtype=np.int8)
        meta = {"format": TRACE_FORMAT, **self.meta}
        atomic_write(path, lambda f: np.savez(f, meta=json.dumps(meta), **arrays))

    def save_csv(self, path: str | Path, robot: Robot | None = None) -> None:
        """Write one CSV row per step: ``t, q_i, qdot_i, h_i, h_d_i, e_i, u_i, sigma_min``.

        With the ``robot``, the ``q`` and ``qdot`` columns are named by joint
        (``q_<joint>``, ``qdot_<joint>``; a continuous joint's pair ``q_<joint>.cos``, ``.sin``,
        :meth:`Robot.coordinate_names`), else numbered.
        """
        cols, blocks = ["t"], [self.t[:, None]]
        names = robot.coordinate_names() if robot is not None else None
        for name in ("q", "qdot", "h", "h_d", "e", "u"):
            arr = getattr(self, name)
            if names is not None and name in ("q", "qdot"):
                cols += [f"{name}_{j}" for j in names[0 if name == "q" else 1]]
            else:
                cols += [f"{name}_{i}" for i in range(arr.shape[1])]
            blocks.append(arr)
        cols.append("sigma_min")
        blocks.append(self.sigma_min[:, None])
        table = np.hstack(blocks)

        def write(f: IO[bytes]) -> None:
            text = io.TextIOWrapper(f, encoding="utf-8", newline="\n")
            np.savetxt(text, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
            text.flush()
            text.detach()  # leave ``f`` open for atomic_write to sync and close

        atomic_write(path, write)

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """Read a trace written by :meth:`save`; errors name the file and what is wrong."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: trace file not found")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {name: np.asarray(z[name], dtype=float) for name in _FIELDS}
                meta = json.loads(str(z["meta"]))
                flags = np.asarray(z["limit_flags"]) if "limit_flags" in z.files else None
        except KeyError as exc:
            raise InputError(f"{path}: not a dqlqr trace (missing array {exc.args[0]!r})") from exc
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"{path}: not a readable .npz trace file ({exc})") from exc
        n = data["t"].shape[0]
        for name in _FIELDS:
            arr = data[name]
            if arr.shape[0] != n or not np.all(np.isfinite(arr)):
                raise InputError(f"{path}: field {name!r} has the wrong length or is not finite")
        if flags is not None and (flags.shape != (n,) or flags.dtype.kind not in "iu"):
            raise InputError(f"{path}: field 'limit_flags' has the wrong length or type")
        meta.pop("format", None)
        return cls(meta=meta, limit_flags=None if flags is None else flags.astype(np.int8), **data)


def simulate(
    robot: Robot,
    q0: ArrayLike,
    trajectory: Trajectory,
    controller: Controller,
    horizon: float,
    step: float,
    *,
    disturbance: BaseDrift | None = None,
    progress: Callable[[int, int], None] | None = None,
    limits: JointLimits | None = None,
    posture: NullspacePosture | None = None,
    align_reference: bool = True,
) -> Trace:
    """Run the closed loop of the module docstring and record it.

    Parameters
    ----------
    robot, q0
        The arm and its start configuration (nq,).
    trajectory
        The reference ``h_d(t)``; must cover ``[0, horizon]``.
    controller
        An :class:`dqlqr.control.Controller` (an LQR controller's schedule must be on this grid).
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
        :attr:`Trace.limit_flags`.
    posture
        A null-space posture term for redundant arms, or None.
    align_reference
        Negate the reference if it starts on the far side of ``h(q0)`` (module docstring).

    Raises
    ------
    InputError
        If ``q0`` is outside the position limits being enforced.
    RunError
        If the run produces a non-finite state (diverged).
    """
    t = time_grid(horizon, step)
    n = len(t) - 1
    trajectory.check_covers(horizon)
    controller.check_grid(n, step)
    q = robot.check_q(q0, "q0")
    if limits is not None:
        limits.check_start(q)
    h_d, dh_d = trajectory.sample(t)
    h_base = disturbance.pose(t) if disturbance is not None and not disturbance.is_zero else None
    h_prev = robot.pose(q) if h_base is None else dq.mul(h_base[0], robot.pose(q))
    sign = reference_sign(h_prev, h_d[0], dh_d[0]) if align_reference else 1.0
    if sign < 0:
        h_d, dh_d = -h_d, -dh_d
    flags = np.zeros(n + 1, dtype=np.int8)

    qs = np.empty((n + 1, robot.nq))
    qdots = np.empty((n + 1, robot.nv))
    hs, es, us = (np.empty((n + 1, 8)) for _ in range(3))
    smin = np.empty(n + 1)
    for k in range(n + 1):
        h, J = robot.pose_and_jacobian(q)
        if h_base is not None:
            h = dq.mul(h_base[k], h)
            J = dq.hplus(h_base[k]) @ J
        if h[0] * h_prev[0] + h[1] * h_prev[1] + h[2] * h_prev[2] + h[3] * h_prev[3] < 0.0:
            h, J = -h, -J
        h_prev = h
        cmd = controller.command(k, h, J, h_d[k], dh_d[k])
        if not np.all(np.isfinite(cmd.qdot)):
            raise RunError(
                f"the closed loop diverged at t = {t[k]:g} s (non-finite joint velocity); "
                "check the weights, the step, and the start configuration"
            )
        qdot = cmd.qdot
        if posture is not None:
            qdot = qdot + posture.velocity(robot, q, J)
        if limits is not None:
            qdot, flags[k] = limits.apply(q, qdot, step)
        qs[k], qdots[k], hs[k], es[k], us[k], smin[k] = q, qdot, h, cmd.e, cmd.u, cmd.sigma_min
        if k < n:
            q = robot.advance(q, qdot * step)
        if progress is not None and k % 100 == 0:
            progress(k, n)
    if progress is not None:
        progress(n, n)
    meta = {
        "robot": robot.spec(),
        "controller": controller.describe(),
        "trajectory": trajectory.describe(),
        "disturbance": disturbance.describe() if disturbance is not None else None,
        "step": float(step),
        "horizon": float(horizon),
        "reference_sign": sign,
        "posture": posture.describe() if posture is not None else None,
        "limits": limits_report(robot, limits, flags, qdots),
    }
    trace = Trace(t, qs, qdots, hs, h_d, es, us, smin, meta, limit_flags=flags)
    from dqlqr.metrics import metrics

    trace.meta["metrics"] = metrics(trace)
    return trace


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
    posture: NullspacePosture | None = None,
    align_reference: bool = True,
    errors: str = "raise",
) -> list[Any]:
    """``m`` closed loops of one robot on one grid: ``[simulate(robot, q0[i], trajectory,
    controllers[i], ...) for i in range(m)]``.

    ``q0`` is one start (nq,) shared by every run or one per run (m, nq). With
    ``errors="raise"`` (the default) the first run that fails raises its
    :class:`~dqlqr.errors.RunError`; with ``errors="return"`` a failed run's place in the list
    holds its ``RunError`` and the other runs complete.
    """
    if errors not in ("raise", "return"):
        raise InputError(f"errors: expected 'raise' or 'return', got {errors!r}")
    controllers = list(controllers)
    starts = np.asarray(q0, dtype=np.float64)
    if starts.ndim == 1:
        starts = np.broadcast_to(starts, (len(controllers), starts.shape[0]))
    out: list[Any] = []
    for qi, c in zip(starts, controllers, strict=True):
        try:
            out.append(
                simulate(
                    robot,
                    qi,
                    trajectory,
                    c,
                    horizon,
                    step,
                    disturbance=disturbance,
                    progress=progress,
                    limits=limits,
                    posture=posture,
                    align_reference=align_reference,
                )
            )
        except RunError as exc:
            if errors == "raise":
                raise
            out.append(exc)
    return out


def reference_sign(
    h0: ArrayLike, h_d0: ArrayLike, dh_d0: ArrayLike | None = None, tol: float = 1e-9
) -> float:
    """``-1.0`` if the reference must be negated to start on the side of ``h0``, else ``1.0``.

    Rotation parts only: the reference is on the far side when ``h0 . h_d(0) < -tol``. At a
    tie (``|h0 . h_d(0)| <= tol``: the start is exactly 180 degrees away, as the paper's) the
    side the reference is moving onto decides, ``h0 . dh_d(0)``; when that is within ``tol`` of
    zero too, the reference is kept. Negating ``h_d`` negates both tests, so a reference and
    its negation always end up the same.
    """
    a = np.asarray(h0, dtype=np.float64)[:4]
    d = float(np.dot(a, np.asarray(h_d0, dtype=np.float64)[:4]))
    if abs(d) <= tol and dh_d0 is not None:
        d = float(np.dot(a, np.asarray(dh_d0, dtype=np.float64)[:4]))
    return -1.0 if d < -tol else 1.0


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
