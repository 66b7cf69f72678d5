"""A closed-loop run as a record: :class:`Trace`, one row per grid step, and its files."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr.errors import InputError
from dqlqr.files import atomic_write, read_npz
from dqlqr.robot import Robot

Array = NDArray[np.float64]


TRACE_FORMAT = 1


_FIELDS = ("t", "q", "qdot", "h", "h_d", "e", "u", "sigma_min")


@dataclass
class Trace:
    """A closed-loop run, one row per grid step ``k = 0..N``.

    Attributes: ``t`` (K,), ``q`` (K, nq), ``qdot`` (K, nv), ``h``, ``h_d``, ``e``, ``u`` (K, 8),
    ``sigma_min`` (K,) (smallest singular value of ``N``; the 6th for arms with more joints),
    ``meta`` (robot, controller,
    trajectory, step, horizon, metrics, limits), and ``limit_flags`` (K,): per step, bit 1
    (:data:`dqlqr.limits.VELOCITY`) when a velocity limit scaled ``qdot`` (or, with the QP,
    a velocity row was active), bit 2 (:data:`dqlqr.limits.POSITION`) when a joint was stopped
    at a position limit (a position row was active), and the constraint stage's bits 4
    (acceleration row), 8 (obstacle row), 16 (the QP was solved), 32 (rows relaxed); the
    final row takes no step (its command is never applied) and flags nothing, so counts of
    these bits over the trace are the counts ``meta`` reports (``infeasible_steps``, ...).
    ``records``: the plant's per-step records (:meth:`dqlqr.loop.plant.Plant.records`, this run's
    ``(K, ...)`` arrays: the dynamic plant's ``tau``, ``qddot``, ``q_true``, ...), empty for
    the kinematic plant; saved in the ``.npz`` under their names. ``u_arm`` (K, 8): the
    task-space velocity the arm realised, ``-N_k qdot_k`` (the command ``u`` as the joints could
    follow it: ``-N N^+ u``, or whatever ``qdot`` was after joint limits and the posture term),
    recorded by the closed loop for the cost ``J`` (:func:`dqlqr.cost.cost`); ``None`` where a
    trace does not have it (a file written before it was recorded: the cost then recomputes it
    from the kinematics).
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
    records: dict[str, NDArray[Any]] = field(default_factory=dict)
    u_arm: Array | None = None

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
        arrays.update(self.records)
        if self.u_arm is not None:
            arrays["u_arm"] = self.u_arm
        meta = {"format": TRACE_FORMAT, **self.meta}
        atomic_write(path, lambda f: np.savez(f, meta=json.dumps(meta), **arrays))

    def save_csv(self, path: str | Path, robot: Robot | None = None) -> None:
        """Write one CSV row per step: ``t, q_i, qdot_i, h_i, h_d_i, e_i, u_i, sigma_min``.

        With the ``robot``, the ``q`` and ``qdot`` columns are named by joint
        (``q_<joint>``, ``qdot_<joint>``; a continuous joint's pair ``q_<joint>.cos``, ``.sin``,
        :meth:`Robot.coordinate_names`), else numbered; then ``tau_i`` for a run on the dynamic
        plant.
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
        if "tau" in self.records:
            cols += [f"tau_{i}" for i in range(self.records["tau"].shape[1])]
            blocks.append(self.records["tau"])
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
        label = f"trace file {str(path)!r}"
        z = read_npz(
            path,
            label=label,
            kind="trace",
            required=(*_FIELDS, "meta"),
            hint="; write it with `dqlqr simulate --out`",
        )
        try:
            data = {name: np.asarray(z[name], dtype=float) for name in _FIELDS}
            meta = json.loads(str(z["meta"]))
        except (TypeError, ValueError) as exc:
            raise InputError(f"{label}: not a dqlqr trace ({exc})") from None
        flags = np.asarray(z["limit_flags"]) if "limit_flags" in z else None
        other = set(z) - {*_FIELDS, "meta", "limit_flags", "u_arm"}
        records = {name: np.asarray(z[name]) for name in sorted(other)}
        n = data["t"].shape[0]
        for name in _FIELDS:
            arr = data[name]
            if arr.shape[0] != n or not np.all(np.isfinite(arr)):
                raise InputError(f"{path}: field {name!r} has the wrong length or is not finite")
        if flags is not None and (flags.shape != (n,) or flags.dtype.kind not in "iu"):
            raise InputError(f"{path}: field 'limit_flags' has the wrong length or type")
        u_arm = None
        if "u_arm" in z:
            u_arm = np.asarray(z["u_arm"])
            if u_arm.shape != (n, 8) or u_arm.dtype.kind != "f" or not np.all(np.isfinite(u_arm)):
                raise InputError(
                    f"{path}: field 'u_arm' has the wrong shape or is not finite "
                    f"(expected ({n}, 8) finite numbers, got shape {u_arm.shape})"
                )
            u_arm = u_arm.astype(np.float64)
        for name, arr in records.items():
            if arr.ndim < 1 or arr.shape[0] != n or arr.dtype.kind not in "biuf":
                raise InputError(f"{path}: record {name!r} has the wrong length or type")
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                raise InputError(f"{path}: record {name!r} is not finite")
        meta.pop("format", None)
        return cls(
            meta=meta,
            limit_flags=None if flags is None else flags.astype(np.int8),
            records=records,
            u_arm=u_arm,
            **data,
        )
