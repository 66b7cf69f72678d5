r"""The closed loop: a kinematic robot driven by a task-space controller, recorded as a Trace.

On the grid ``t_k = k step``, ``k = 0..N``:

    ``h_k = h_b(t_k) FK(q_k)``, ``(qdot_k, u_k) = controller(h_k, J_k, h_d(t_k), dh_d(t_k))``,
    ``q_{k+1} = integrate(q_k, qdot_k step)``

(the joints follow their velocity command exactly: the paper's kinematic simulation, forward
Euler for arms with ``nq == nv``). ``h_b`` is the base pose of a drifting base
(:class:`dqlqr.disturbance.BaseDrift`), the identity without one; the Jacobian is then
``H8+(h_b) J``. The row ``k = N`` records the state reached and the command computed there.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr import dualquat as dq
from dqlqr.control import Controller
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import InputError, RunError
from dqlqr.robot import Robot
from dqlqr.trajectory import Trajectory

Array = NDArray[np.float64]

TRACE_FORMAT = 1
_FIELDS = ("t", "q", "qdot", "h", "h_d", "e", "u", "sigma_min")


def time_grid(horizon: float, step: float) -> Array:
    """The grid ``t_k = k step``, ``k = 0..N``, ``N = round(horizon / step)``.

    ``step`` must divide ``horizon`` (to 1e-9 relative), both finite and positive.
    """
    for name, v in (("horizon", horizon), ("step", step)):
        if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
            raise InputError(f"{name}: expected a finite number of seconds > 0, got {v!r}")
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
    ``sigma_min`` (K,) (smallest singular value of ``N``), and ``meta`` (robot, controller,
    trajectory, step, horizon, metrics).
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
        meta = {"format": TRACE_FORMAT, **self.meta}
        _atomic_write(Path(path), lambda f: np.savez(f, meta=json.dumps(meta), **arrays))

    def save_csv(self, path: str | Path) -> None:
        """Write one CSV row per step: ``t, q_i, qdot_i, h_i, h_d_i, e_i, u_i, sigma_min``."""
        cols, blocks = ["t"], [self.t[:, None]]
        for name in ("q", "qdot", "h", "h_d", "e", "u"):
            arr = getattr(self, name)
            cols += [f"{name}_{i}" for i in range(arr.shape[1])]
            blocks.append(arr)
        cols.append("sigma_min")
        blocks.append(self.sigma_min[:, None])
        table = np.hstack(blocks)

        def write(f: Any) -> None:
            np.savetxt(f, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")

        _atomic_write(Path(path), write, binary=False)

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
        except KeyError as exc:
            raise InputError(f"{path}: not a dqlqr trace (missing array {exc.args[0]!r})") from exc
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"{path}: not a readable .npz trace file ({exc})") from exc
        n = data["t"].shape[0]
        for name in _FIELDS:
            arr = data[name]
            if arr.shape[0] != n or not np.all(np.isfinite(arr)):
                raise InputError(f"{path}: field {name!r} has the wrong length or is not finite")
        meta.pop("format", None)
        return cls(meta=meta, **data)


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

    Raises
    ------
    RunError
        If the run produces a non-finite state (diverged).
    """
    t = time_grid(horizon, step)
    n = len(t) - 1
    trajectory.check_covers(horizon)
    controller.check_grid(n, step)
    q = robot.check_q(q0, "q0")
    h_d, dh_d = trajectory.sample(t)
    h_base = disturbance.pose(t) if disturbance is not None and not disturbance.is_zero else None

    qs = np.empty((n + 1, robot.nq))
    qdots = np.empty((n + 1, robot.nv))
    hs, es, us = (np.empty((n + 1, 8)) for _ in range(3))
    smin = np.empty(n + 1)
    for k in range(n + 1):
        h, J = robot.pose_and_jacobian(q)
        if h_base is not None:
            h = dq.mul(h_base[k], h)
            J = dq.hplus(h_base[k]) @ J
        cmd = controller.command(k, h, J, h_d[k], dh_d[k])
        if not np.all(np.isfinite(cmd.qdot)):
            raise RunError(
                f"the closed loop diverged at t = {t[k]:g} s (non-finite joint velocity); "
                "check the weights, the step, and the start configuration"
            )
        qs[k], qdots[k], hs[k], es[k], us[k], smin[k] = q, cmd.qdot, h, cmd.e, cmd.u, cmd.sigma_min
        if k < n:
            q = robot._pin.integrate(robot.model, q, cmd.qdot * step)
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
    }
    trace = Trace(t, qs, qdots, hs, h_d, es, us, smin, meta)
    from dqlqr.metrics import metrics

    trace.meta["metrics"] = metrics(trace)
    return trace


def _atomic_write(path: Path, write: Callable[[Any], None], binary: bool = True) -> None:
    """Write through a temporary file in the same folder, then rename: never a partial file."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: the output folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
