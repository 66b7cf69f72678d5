r"""What the closed loop drives: the arm, batched over the ``m`` runs of one loop.

The loop (:func:`dqlqr.loop.simulate_many`) talks to a plant through these calls (all
arrays batched over the runs, first axis ``m``):

0. ``plant.start(robot, q0 (m, nq), step, n_steps)`` once, before the first step (a plant
   that cannot drive ``robot`` or run on this grid raises :class:`~dqlqr.errors.InputError`
   here, before any step);
1. per control step ``k = 0..N``: ``plant.measured()`` -> ``Q (m, nq)``, the joint positions
   the controller sees at ``t_k``;
2. the loop computes the joint-velocity command ``Qdot (m, nv)`` from them;
3. for ``k < N``: ``plant.apply(Qdot, step)``, the arm follows the command over
   ``[t_k, t_{k+1})``;
4. after the last step, ``plant.records()`` -> ``{name: (m, N + 1, ...)}``: per-step records
   of what the arm did, for the trace (row ``k`` of run ``i`` belongs to the trace row ``k``);
   and ``plant.describe(run=i)`` for run ``i``'s metadata.

:class:`KinematicPlant` is the paper's simulation: the joints follow their velocity command
exactly, ``q_{k+1} = integrate(q_k, qdot_k step)`` (forward Euler for arms with ``nq == nv``);
it has no records. :class:`DynamicPlant` is a rigid-body arm behind a joint-velocity loop.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]


class Plant(ABC):
    """The arm the closed loop drives, for ``m`` runs at once (module docstring)."""

    kind: str = "plant"

    @abstractmethod
    def start(self, robot: Any, q0: Array, step: float, n_steps: int) -> None:
        """Reset to the start configurations ``q0 (m, nq)`` for a run of ``n_steps`` steps."""

    @abstractmethod
    def measured(self) -> Array:
        """The joint positions ``(m, nq)`` the controller sees now."""

    @abstractmethod
    def apply(self, qdot: Array, step: float) -> None:
        """Follow the joint-velocity command ``qdot (m, nv)`` for one control step."""

    def records(self) -> dict[str, Array]:
        """Per-step records ``{name: (m, n_steps + 1, ...)}`` of the run just done (none here)."""
        return {}

    def describe(self, run: int | None = None) -> dict[str, Any]:
        """JSON-able description for metadata: of run ``run`` of the batch, or of the plant."""
        return {"kind": self.kind}


class KinematicPlant(Plant):
    """The joints follow the command exactly: ``q_{k+1} = integrate(q_k, qdot_k step)``."""

    kind = "kinematic"

    def start(self, robot: Any, q0: Array, step: float, n_steps: int) -> None:
        self.robot = robot
        self.q = np.array(q0, dtype=np.float64)

    def measured(self) -> Array:
        return self.q

    def apply(self, qdot: Array, step: float) -> None:
        self.q = self.robot.advance_many(self.q, qdot * step)


#: Inner joint-velocity loops of :class:`DynamicPlant`.
INNER_LOOPS: tuple[str, ...] = ("computed_torque", "pd")

_DEFAULT_PLANT_STEP = 1e-4


def missing_inertia_links(robot: Any) -> list[str]:
    """The links moved by a joint of ``robot`` whose body has no inertia (zero mass).

    Pinocchio gives a URDF link without ``<inertial>`` a zero inertia (fixed children are
    merged into their parent body first). The articulated-body algorithm needs every moving
    body's inertia, and dqlqr does not invent one: a non-empty answer means no dynamic plant.
    """
    model = robot.model
    names = []
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        if float(inertia.mass) > 0.0 or np.any(np.asarray(inertia.inertia) != 0.0):
            continue
        links = [
            str(f.name)
            for f in model.frames
            if int(f.parentJoint) == j and str(f.type).endswith("BODY")
        ]
        names.append(links[0] if links else str(model.names[j]))
    return names


def _per_run(value: Any, name: str, what: str) -> Array:
    """A scalar or a 1-D sequence (one value per run) as a float array; ``name: ...`` if not."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError.about(name, f"expected {what} (or one per run), got {value!r}") from None
    if arr.ndim > 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise InputError.about(name, f"expected {what} (or one per run), got {value!r}")
    return arr


class DynamicPlant(Plant):
    r"""A rigid-body arm (Pinocchio) behind a joint-velocity interface, for ``m`` runs at once.

    Per control step ``k`` the command computed from the measurement at ``t_k`` reaches the
    arm ``latency`` control periods later (a FIFO, zeros before the first one arrives) and is
    held over the period (zero-order hold). The period is cut into ``n = step_control / step``
    sub-steps of ``dt = step``; each sub-step, with ``c`` the held command and ``(q, v)`` the
    arm's state:

    - ``inner = "computed_torque"``: ``tau = M(q) Kv (c - v) + nle(q, v)`` with
      ``Kv = bandwidth I`` (``pin.rnea(q, v, Kv (c - v))``, which is exactly that);
    - ``inner = "pd"``: ``tau = Kv' (c - v) + g(q)``, no inertia model at run time, with the
      diagonal gain ``Kv' = bandwidth diag(M(q_0))`` fixed once from the start configuration
      (so each joint's loop has about the bandwidth there);
    - ``torque_limits``: ``tau_i`` is clipped to ``[-effort_i, effort_i]`` (the URDF's
      ``effort``), and the period counted as saturated when any joint clipped (without
      limits the effort is still reported, for the ratio ``|tau_i| / effort_i``);
    - forward dynamics ``qddot = M(q)^-1 (tau - nle(q, v))`` by ``pin.aba``, integrated by
      semi-implicit Euler, first order: ``v <- v + qddot dt``, ``q <- integrate(q, v dt)``.

    Without saturation the computed-torque loop makes every joint a first-order lag,
    ``d v / dt = bandwidth (c - v)``: the kinematic plant is its limit ``bandwidth -> inf``.

    ``measured()`` is the true ``q(t_k)`` plus Gaussian noise of standard deviation ``noise``
    rad on every coordinate (drawn in the tangent space, ``integrate(q, n)``), from
    ``numpy.random.default_rng(seed)``: one generator per run, so equal seeds give equal
    noise (the default: every run of a batch sees the same noise, a paired comparison), and a
    run gets the same noise alone as in a batch. ``bandwidth``, ``latency``, ``noise`` and
    ``seed`` take one value or one per run.

    :meth:`records` gives per-step arrays ``(m, K, ...)`` (``K = n_steps + 1``), row ``k`` at
    the first sub-step of period ``k`` (row ``N`` from the state reached, with the last command
    held): ``tau``, ``qddot``, ``q_true``, ``qdot_true`` (the arm's state; ``q`` of the trace
    is what the controller measured), ``tau_peak`` (``max |tau_i|`` over the period's
    sub-steps), ``tau_variation`` (``sum_j ||tau_j - tau_{j-1}||`` over the period's sub-steps,
    from the last one before; before ``t = 0`` the arm rests, ``tau_{-1} = g(q_0)``: so its sum
    is ``integral ||d tau / dt|| dt`` of the applied torque) and ``saturated`` (bool).
    """

    kind = "dynamic"

    def __init__(
        self,
        *,
        step: float = _DEFAULT_PLANT_STEP,
        inner: str = "computed_torque",
        bandwidth: float | Sequence[float] = 200.0,
        torque_limits: bool = True,
        latency: int | Sequence[int] = 0,
        noise: float | Sequence[float] = 0.0,
        seed: int | Sequence[int] = 0,
    ) -> None:
        if not (isinstance(step, int | float) and not isinstance(step, bool)) or not (
            math.isfinite(step) and step > 0
        ):
            raise InputError.about("step", f"expected a plant step in seconds > 0, got {step!r}")
        if inner not in INNER_LOOPS:
            raise InputError.about(
                "inner", f"expected one of {', '.join(INNER_LOOPS)}, got {inner!r}"
            )
        if not isinstance(torque_limits, bool | np.bool_):
            raise InputError.about(
                "torque_limits", f"expected true or false, got {torque_limits!r}"
            )
        bw = _per_run(bandwidth, "bandwidth", "a bandwidth >= 0 in rad/s")
        if np.any(bw < 0):
            raise InputError.about(
                "bandwidth", f"expected a bandwidth >= 0 in rad/s, got {bandwidth!r}"
            )
        if np.any(bw * step >= 1.0):
            raise InputError.about(
                "bandwidth",
                f"{float(np.max(bw)):g} rad/s is too fast for the plant step "
                f"{step:g} s (expected bandwidth * step < 1, or the inner loop overshoots; "
                f"use step <= {0.5 / float(np.max(bw)):.3g} s)",
            )
        lat = _per_run(latency, "latency", "a whole number of control periods >= 0")
        if np.any(lat < 0) or np.any(lat != np.round(lat)) or isinstance(latency, bool):
            raise InputError.about(
                "latency", f"expected a whole number of control periods >= 0, got {latency!r}"
            )
        sd = _per_run(noise, "noise", "a standard deviation >= 0 in rad")
        if np.any(sd < 0):
            raise InputError.about(
                "noise", f"expected a standard deviation >= 0 in rad, got {noise!r}"
            )
        seeds = np.atleast_1d(np.asarray(seed))
        if (
            seeds.ndim != 1
            or seeds.dtype.kind not in "iu"
            or isinstance(seed, bool)
            or np.any(seeds < 0)
        ):
            raise InputError.about(
                "seed", f"expected a whole number >= 0 (or one per run), got {seed!r}"
            )
        self.settings: dict[str, Any] = {
            "step": step,
            "inner": inner,
            "bandwidth": bandwidth,
            "torque_limits": torque_limits,
            "latency": latency,
            "noise": noise,
            "seed": seed,
        }
        self.step = float(step)
        self.inner = inner
        self.bandwidth = bw
        self.torque_limits = bool(torque_limits)
        self.latency = lat.astype(np.int64)
        self.noise = sd
        self.seed = seeds.astype(np.int64)

    # ------------------------------------------------------------------ the loop's calls

    def check_robot(self, robot: Any) -> None:
        """Raise :class:`InputError` if ``robot`` has no dynamics data or no torque limits."""
        missing = missing_inertia_links(robot)
        if missing:
            raise InputError(
                f"robot {robot.name!r}: the {self.kind} plant needs the inertia of every moving "
                f"link, and {', '.join(missing)} "
                f"{'have' if len(missing) > 1 else 'has'} none (no <inertial> in the URDF); "
                "add measured inertias to the URDF or use the kinematic plant"
            )
        if self.torque_limits:
            effort = np.asarray(robot.model.effortLimit, dtype=np.float64)
            bad = [
                name
                for name, e in zip(robot.joint_names, effort, strict=False)
                if not (math.isfinite(e) and e > 0)
            ]
            if bad or len(effort) != robot.nv:
                raise InputError.about(
                    "torque_limits",
                    f"robot {robot.name!r} has no positive effort limit for "
                    f"joint(s) {', '.join(bad)} in its URDF; expected effort > 0 on every "
                    "joint, or torque_limits = false",
                )

    def substeps(self, step: float) -> int:
        """The number of plant steps in the control step ``step``; ``step: ...`` if it is not
        a whole number (to 1e-9 relative)."""
        n_sub = round(step / self.step)
        if n_sub < 1 or abs(n_sub * self.step - step) > 1e-9 * step:
            raise InputError.about(
                "step",
                f"the plant step {self.step:g} s does not divide the control step "
                f"{step:g} s (expected control step / plant step to be a whole number, got "
                f"{step / self.step:.6g})",
            )
        return n_sub

    def start(self, robot: Any, q0: Array, step: float, n_steps: int) -> None:
        import pinocchio as pin

        self.check_robot(robot)
        q0 = np.array(q0, dtype=np.float64, ndmin=2)
        m, nv = q0.shape[0], robot.nv
        n_sub = self.substeps(step)
        self.robot, self.m, self.n_sub, self.n_steps = robot, m, n_sub, int(n_steps)
        self.k = 0
        self._setup_runs(m)
        self._pool = pin.ModelPool(robot.model, 1)
        self._aba, self._rnea = pin.abaInParallel, pin.rneaInParallel
        self.effort = np.asarray(robot.model.effortLimit, dtype=np.float64).copy()
        self._limit = self.effort if self.torque_limits else None
        self.q = q0.copy()
        self.v = np.zeros((m, nv))
        self._euler = robot.nq == nv  # integrate(q, v dt) is q + v dt
        if self.inner == "pd":
            data = robot.model.createData()
            diag = np.array([np.diag(pin.crba(robot.model, data, qi)) for qi in q0])
            self._kv_pd = self._kv * diag
        self._allocate(m, nv, robot.nq)
        self._prev = np.zeros((m, nv))  # the last applied torque; at rest, g(q0)
        self._rnea(1, self._pool, self.q.T, self._zeros.T, self._zeros.T, self._prev.T)
        # Pinocchio's batched calls take (n, m) columns: transposed views, made once (the
        # arrays are updated in place from here on)
        self._qT, self._vT, self._tmpT = self.q.T, self.v.T, self._tmp.T
        self._tauT, self._accT, self._zerosT = self._tau.T, self._acc.T, self._zeros.T
        self._rawT = [row.T for row in self._raw]
        self._measure()

    def _setup_runs(self, m: int) -> None:
        """The per-run settings broadcast to the ``m`` runs, and the noise generators."""
        per_run = {}
        for name in ("bandwidth", "latency", "noise", "seed"):
            value = getattr(self, name)
            if value.size not in (1, m):
                raise InputError.about(
                    name, f"{value.size} values for {m} runs (expected one, or one per run)"
                )
            per_run[name] = np.broadcast_to(value, (m,)).copy()
        self._kv = per_run["bandwidth"][:, None]
        self._lat = per_run["latency"]
        self._sd = per_run["noise"]
        self._rngs = [np.random.default_rng(int(s)) for s in per_run["seed"]]

    def _allocate(self, m: int, nv: int, nq: int) -> None:
        """The FIFO, the work arrays and the records of a run of ``m`` arms."""
        size = int(self._lat.max()) + 1
        self._fifo = np.zeros((size, m, nv))
        self._cmd = np.zeros((m, nv))
        self._zeros = np.zeros((m, nv))
        self._tmp = np.zeros((m, nv))
        self._dq = np.zeros((m, nv))
        self._tau = np.zeros((m, nv))
        self._acc = np.zeros((m, nv))
        # the inner loop's torques of one period, before clipping (one row per sub-step)
        self._raw = np.zeros((self.n_sub, m, nv))
        K = self.n_steps + 1
        self._rec = {
            "tau": np.zeros((m, K, nv)),
            "qddot": np.zeros((m, K, nv)),
            "q_true": np.zeros((m, K, nq)),
            "qdot_true": np.zeros((m, K, nv)),
            "tau_peak": np.zeros((m, K, nv)),
            "tau_variation": np.zeros((m, K)),
            "saturated": np.zeros((m, K), dtype=bool),
        }

    def measured(self) -> Array:
        return self._meas

    def apply(self, qdot: Array, step: float) -> None:
        k, fifo = self.k, self._fifo
        fifo[k % fifo.shape[0]] = qdot
        cmd = fifo[(k - self._lat) % fifo.shape[0], np.arange(self.m)]
        cmd[k < self._lat] = 0.0
        self._cmd = cmd
        rec = self._rec
        rec["q_true"][:, k] = self.q
        rec["qdot_true"][:, k] = self.v
        raw = self._raw
        for i in range(self.n_sub):
            self._substep(cmd, i)
            if i == 0:
                rec["qddot"][:, k] = self._acc
        # the period's records from its sub-steps' torques, all at once
        limit = self._limit
        applied = raw if limit is None else np.clip(raw, -limit, limit)
        steps = np.diff(applied, axis=0, prepend=self._prev[None])
        rec["tau"][:, k] = applied[0]
        rec["tau_peak"][:, k] = np.max(np.abs(applied), axis=0)
        rec["tau_variation"][:, k] = np.sum(np.sqrt(np.sum(steps * steps, axis=2)), axis=0)
        if limit is not None:
            rec["saturated"][:, k] = np.any(np.abs(raw) > limit, axis=(0, 2))
        self._prev = applied[-1].copy()
        self.k = k + 1
        self._measure()

    def records(self) -> dict[str, Array]:
        """The per-step records of the class docstring, ``(m, K, ...)``; row ``N`` filled now."""
        k = min(self.k, self.n_steps)
        rec = self._rec
        raw, tau, self._acc[:] = self._final_torque_and_acc()
        rec["q_true"][:, k] = self.q
        rec["qdot_true"][:, k] = self.v
        rec["tau"][:, k] = tau
        rec["qddot"][:, k] = self._acc
        rec["tau_peak"][:, k] = np.abs(tau)
        rec["tau_variation"][:, k] = np.linalg.norm(tau - self._prev, axis=1)
        rec["saturated"][:, k] = self._limit is not None and np.any(raw != tau, axis=1)
        return {name: a.copy() for name, a in rec.items()}

    def describe(self, run: int | None = None) -> dict[str, Any]:
        """The settings (per-run ones as given, or run ``run``'s value), and after
        :meth:`start` the URDF's ``effort``."""

        def one(a: NDArray[Any]) -> Any:
            flat = a.reshape(-1).tolist()
            if run is not None and len(flat) > 1:
                return flat[run]
            return flat[0] if len(flat) == 1 else flat

        return {
            "kind": self.kind,
            "step": self.step,
            "integrator": "semi-implicit Euler on pin.aba",
            "inner": self.inner,
            "bandwidth": one(self.bandwidth),
            "torque_limits": self.torque_limits,
            "latency": one(self.latency),
            "noise": one(self.noise),
            "seed": one(self.seed),
            **({"effort": self.effort.tolist()} if hasattr(self, "effort") else {}),
        }

    # ------------------------------------------------------------------ the arm

    def true_state(self) -> tuple[Array, Array]:
        """The arm's joint positions ``(m, nq)`` and velocities ``(m, nv)`` now (copies)."""
        return self.q.copy(), self.v.copy()

    def advance_with_torque(self, tau: Array, n_substeps: int) -> None:
        """Integrate the arm under the joint torques ``tau (m, nv)`` (no inner loop, no
        limits) for ``n_substeps`` plant steps: the integrator alone, as the loop uses it."""
        t = np.array(np.broadcast_to(tau, self.v.shape), dtype=np.float64)
        for _ in range(n_substeps):
            self._aba(1, self._pool, self._qT, self._vT, t.T, self._accT)
            self._integrate()

    def _final_torque_and_acc(self) -> tuple[Array, Array, Array]:
        """At the state reached, under the last command: the inner loop's torque, the torque
        applied (clipped) and the acceleration it gives (``pin.aba``)."""
        self._inner_loop(self._cmd, 0)
        raw = self._raw[0].copy()
        tau = raw if self._limit is None else np.clip(raw, -self._limit, self._limit)
        acc = np.zeros_like(tau)
        self._aba(1, self._pool, self.q.T, self.v.T, tau.T, acc.T)
        return raw, tau, acc

    def _substep(self, cmd: Array, i: int) -> None:
        """Plant step ``i`` of the period under the held command: the inner loop's torque into
        the period's row ``i``, the torque limits, ``pin.aba`` and semi-implicit Euler."""
        self._inner_loop(cmd, i)
        limit = self._limit
        if limit is None:
            tauT = self._rawT[i]
        else:
            tau, tauT = self._tau, self._tauT
            np.minimum(self._raw[i], limit, out=tau)
            np.maximum(tau, -limit, out=tau)
        self._aba(1, self._pool, self._qT, self._vT, tauT, self._accT)
        self._integrate()

    def _inner_loop(self, cmd: Array, i: int) -> None:
        """The inner loop's torque ``(m, nv)`` for the held command ``cmd``, into the period's
        row ``i``: ``rnea(q, v, Kv (c - v))`` (computed torque) or ``Kv' (c - v) + rnea(q, 0, 0)``
        (PD)."""
        err = np.subtract(cmd, self.v, out=self._tmp)
        if self.inner == "computed_torque":
            err *= self._kv
            self._rnea(1, self._pool, self._qT, self._vT, self._tmpT, self._rawT[i])
        else:
            self._rnea(1, self._pool, self._qT, self._zerosT, self._zerosT, self._rawT[i])
            err *= self._kv_pd
            self._raw[i] += err

    def _integrate(self) -> None:
        """``v <- v + qddot dt``, then ``q <- integrate(q, v dt)``, in place."""
        dt, dq = self.step, self._dq
        self.v += np.multiply(self._acc, dt, out=dq)
        np.multiply(self.v, dt, out=dq)
        if self._euler:
            self.q += dq
        else:
            self.q[:] = self.robot.advance_many(self.q, dq)

    def _measure(self) -> None:
        if np.any(self._sd > 0):
            nv = self.robot.nv
            noise = np.array(
                [rng.normal(0.0, sd, nv) for rng, sd in zip(self._rngs, self._sd, strict=True)]
            )
            self._meas = self.robot.advance_many(self.q, noise)
        else:
            self._meas = self.q.copy()
