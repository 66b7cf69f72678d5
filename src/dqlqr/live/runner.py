r"""The clocked runner: the controller on an arm, one period per cycle, on the monotonic clock.

The run has ``round(duration * rate) + 1`` slots of one period each, ``start + i / rate``; a
cycle starts at its slot and does: ``t, q = arm.read()`` -> the step of the offline loop's batch of
one (:func:`dqlqr.loop.batch.run_step` and :func:`~dqlqr.loop.batch.joint_stage`, with the
reference and the law taken at the arm's time ``t`` instead of a grid row) ->
``arm.command(qdot)``. Recorded per cycle: the row of a :class:`~dqlqr.loop.Trace` (at the
arm's times), the compute time (after ``read`` returns to before ``command``: the step and the
command's finiteness check), the period (from the cycle before's start) and the lateness (start
minus scheduled start). A cycle whose command
goes out after its deadline (its slot's end) is a deadline miss: counted, never hidden; the
slots it overran get no cycle (counted as ``skipped``), so the run keeps to the clock and ends
at ``duration``.

**Safety.** Every read is checked before anything is computed from it (:class:`Watch`): the
arm's time must be finite, start within :data:`CLOCK_PERIODS` periods of zero, never step back,
and never run more than :data:`CLOCK_PERIODS` periods ahead of the loop's own clock between two
reads; each joint may not move more than the last two commands allow for the time that passed
plus :data:`POSITION_TOLERANCE`, nor stand further than that outside its URDF limits. Every
command is bounded by the URDF's velocity limits (unless the scenario's ``[live]
velocity_limits = false`` or ``velocity_limits=False`` opts out): the constraint stage's rows
where ``[limits]`` is on, then, whatever came out of the step, ``s = max_i |qdot_i| / v_i``
and, if ``s > 1``, ``qdot <- qdot (1 - 1e-12) / s``: the whole command scaled by one factor,
the direction kept, so the fastest joint (relative to its limit) runs at its limit and no
joint above its own; counted, and the speed asked recorded per cycle (``speed_ratio``). A
command that is not finite is never sent.

The run ends early on Ctrl-C (:class:`Interrupts`: the first sets a flag the loop checks at each
cycle's start; a second raises once, out of an arm's ``read`` that blocks; any more are
ignored until the arm is stopped), on a check that fails, on anything the arm, the controller
or ``on_cycle`` raises (``KeyboardInterrupt`` and ``SystemExit`` too), a non-finite command, or
``max_missed`` consecutive deadline misses. Every way out ends in :func:`safe_stop`:
``arm.command(zeros)``, ``arm.stop()`` (each attempted whatever the other did, Ctrl-C ignored
meanwhile), then the trace recorded so far is written (``out``, atomically) with
``meta["interrupted"]`` the reason. :class:`LiveRun` says what happened; its ``exit_code`` is 0,
130 (Ctrl-C, a ``KeyboardInterrupt``) or 1 (anything else, and a ``command(zeros)`` or
``stop()`` that raised, even after a run that finished).

**Wait.** Between cycles the loop waits by a policy (:data:`WAITS`): ``sleep`` to the cycle's
start, ``spin`` on the clock, or ``hybrid`` (the default): sleep to :data:`HYBRID_MARGIN` before
the start, run the cycle's step once on the last reading (:meth:`Cycle.warm`, its result
dropped: after a sleep the code and data of the step are out of the caches, and the first step
after waking costs about three times the next), then spin to the start.

**Real-time hygiene.** No garbage collection inside the loop (``gc.collect``, ``gc.freeze``,
``gc.disable``; restored after), the records preallocated, the reference sampled ahead
(:class:`~dqlqr.live.reference.ReferenceTable`: ``h_d`` and ``dh_d`` at the time by one
product, with the run's sign; a :class:`~dqlqr.streaming.StreamingReference` is asked at each
cycle's time instead, for what has arrived), the LQR law at the time by one product
(:class:`~dqlqr.planner.spline.ScheduleSpline`), and optionally the real-time scheduler
(``SCHED_FIFO``) where the OS allows it (``meta["realtime"]`` says whether it was granted, and
why not). numpy still allocates a few small arrays per cycle, its results (``np.dot`` into a
preallocated ``out=`` costs more than into a new small array: 1.5 against 1.2 us here).
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr import dualquat as dq
from dqlqr import sign as signs
from dqlqr.constraints import ConstraintStage, check_start
from dqlqr.control import Controller
from dqlqr.dualquat import hminus_c8
from dqlqr.errors import InputError
from dqlqr.live.arm import Arm
from dqlqr.live.reference import ReferenceTable
from dqlqr.loop.batch import joint_stage, run_step
from dqlqr.loop.trace import Trace
from dqlqr.streaming import StreamingReference

Array = NDArray[np.float64]


#: Exit codes of a live run: finished, failed (arm, command, misses), interrupted (Ctrl-C).
EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130


@dataclass
class LiveRun:
    """The outcome of :func:`run`: the trace (cycles done), timing, and why it ended early."""

    trace: Trace
    timing: dict[str, Any]
    interrupted: str | None = None
    exit_code: int = EXIT_OK
    error: BaseException | None = None
    out: Path | None = None
    safety: dict[str, Any] = field(default_factory=dict)


def timing_summary(
    compute_ns: NDArray[Any], period_ns: NDArray[Any], lateness_ns: NDArray[Any], missed: int
) -> dict[str, Any]:
    """``{"cycles", "missed", "compute_p50_us", "compute_p99_us", "compute_max_us",
    "period_p99_us", ...}`` of the per-cycle records (nanoseconds)."""
    n = int(compute_ns.size)
    out: dict[str, Any] = {"cycles": n, "missed": int(missed)}
    if n == 0:
        return out
    c = compute_ns / 1e3
    out["compute_p50_us"] = float(np.percentile(c, 50))
    out["compute_p99_us"] = float(np.percentile(c, 99))
    out["compute_max_us"] = float(c.max())
    if n > 1:
        p = period_ns[1:] / 1e3
        out["period_p50_us"] = float(np.percentile(p, 50))
        out["period_p99_us"] = float(np.percentile(p, 99))
        out["period_max_us"] = float(p.max())
    late = lateness_ns / 1e3
    out["lateness_p99_us"] = float(np.percentile(late, 99))
    out["lateness_max_us"] = float(late.max())
    return out


@contextlib.contextmanager
def no_gc() -> Iterator[None]:
    """No garbage collection in the block: collect, freeze what is alive, disable; restored."""
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was:
            gc.enable()


@contextlib.contextmanager
def realtime_priority(requested: bool, report: dict[str, Any]) -> Iterator[None]:
    """``SCHED_FIFO`` at a middle priority for this process in the block, if ``requested`` and
    the OS allows it; ``report`` gets ``requested``, ``granted`` and, if not, ``reason``."""
    report.update(requested=requested, granted=False)
    setter = getattr(os, "sched_setscheduler", None)
    if not requested:
        yield
        return
    if setter is None:
        report["reason"] = "this OS has no sched_setscheduler"
        yield
        return
    before = os.sched_getscheduler(0)
    before_param = os.sched_getparam(0)
    try:
        prio = (
            os.sched_get_priority_min(os.SCHED_FIFO) + os.sched_get_priority_max(os.SCHED_FIFO)
        ) // 2
        setter(0, os.SCHED_FIFO, os.sched_param(prio))
        report.update(granted=True, policy="SCHED_FIFO", priority=prio)
    except OSError as exc:
        report["reason"] = (
            f"SCHED_FIFO refused ({exc.strerror or exc}): needs CAP_SYS_NICE or an rtprio limit "
            "(ulimit -r)"
        )
    try:
        yield
    finally:
        if report["granted"]:
            with contextlib.suppress(OSError):
                setter(0, before, before_param)


@contextlib.contextmanager
def short_switch(interval: float = 1e-4) -> Iterator[None]:
    """The interpreter's thread switch interval at ``interval`` s in the block (default 5 ms):
    a worker thread (a receding-horizon replan) then hands the loop the GIL within 0.1 ms of
    its wake-up instead of 5 ms."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(interval)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


class Interrupts:
    """Ctrl-C (SIGINT) in a live run: the first sets :attr:`requested` (the loop checks it at
    each cycle's start, so a step is never cut in the middle); the second, while the loop runs,
    raises :class:`KeyboardInterrupt` once (out of an arm's ``read`` that blocks, say); any more,
    and any during the safe stop, are counted and ignored until the arm is stopped and the trace
    written (:func:`run`). Installed by :meth:`installed`, the old handler restored after."""

    def __init__(self) -> None:
        self.count = 0
        self.stopping = False
        self.stopped = False  # safe_stop done

    @property
    def requested(self) -> bool:
        return self.count > 0

    def handler(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count >= 2 and not self.stopping:
            self.stopping = True  # raised once: the safe stop is never cut
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self) -> Iterator[Interrupts]:
        try:
            old = signal.signal(signal.SIGINT, self.handler)
        except ValueError:  # not the main thread: Ctrl-C stays what it was
            yield self
            return
        try:
            yield self
        finally:
            signal.signal(signal.SIGINT, old)


#: How the runner waits for a cycle's start (``wait``): ``"sleep"`` (``time.sleep`` to the
#: start), ``"spin"`` (read the clock until the start: a core busy all the time), ``"hybrid"``
#: (sleep to ``margin`` before the start, spin the rest; the default).
WAITS: tuple[str, ...] = ("sleep", "spin", "hybrid")
#: The hybrid wait's default margin (s), chosen from ``benchmarks/bench_live.py`` on this
#: project's 2-core VM: the margins 0.2, 0.3, 0.5 and 0.7 ms side by side at 1 kHz
#: (``docs/howto/live-loop.md``, the wait policy table).
HYBRID_MARGIN = 3e-4


def wait_until(
    target: float,
    wait: str = "hybrid",
    margin: float = HYBRID_MARGIN,
    clock: Callable[[], float] = time.monotonic,
    warm: Callable[[], object] | None = None,
) -> float:
    """Wait for ``target`` (on ``clock``) by the policy ``wait`` (:data:`WAITS`); the time of
    waking (``sleep`` may wake a little after ``target``, the others on it). ``hybrid`` calls
    ``warm()`` once on waking from its sleep, before it spins."""
    now = clock()
    if wait != "spin":
        lead = margin if wait == "hybrid" else 0.0
        if target - now > lead:
            time.sleep(target - now - lead)
            if warm is not None and wait == "hybrid":
                warm()
        now = clock()
        if wait == "sleep":
            return now
    while now < target:
        now = clock()
    return now


#: The arm's clock may run ahead of the loop's by this many periods between two reads (and
#: start this many periods from zero) before the run stops.
CLOCK_PERIODS = 5
#: A joint may move this much (rad, or m) beyond what the last two commands allow between two
#: reads, and stand this far outside its URDF limits, before the run stops.
POSITION_TOLERANCE = 0.01
#: A command bounded by the velocity limits is scaled to this fraction of them (at the
#: fastest joint relative to its limit): the rounding of the product never lands above.
BOUNDED_TO = 1.0 - 1e-12


class Watch:
    """The checks of every read, before anything is computed from it (module docstring,
    **Safety**): the arm's clock and its joint positions. Each returns None, or the message
    that ends the run."""

    def __init__(self, robot: Any, q0: Array, period: float, tolerance: float) -> None:
        self.robot, self.period, self.tolerance = robot, period, tolerance
        self.slack = CLOCK_PERIODS * period
        self.names = robot.coordinate_names()[1]
        self.same_size = robot.nq == robot.nv
        limits = [
            (iq, iv, lo, hi)
            for iq, iv, lo, hi in (
                (iq, iv, float(robot.lower_limits[iq]), float(robot.upper_limits[iq]))
                for iq, iv in _scalar_joints(robot)
            )
            if math.isfinite(lo) or math.isfinite(hi)
        ]
        self.idx_q = np.array([x[0] for x in limits], dtype=np.intp)
        self.idx_v = [x[1] for x in limits]
        self.lower = np.array([x[2] for x in limits]) - tolerance
        self.upper = np.array([x[3] for x in limits]) + tolerance
        # before the first read: the arm at rest at the scenario's q0, at time 0
        self.t, self.q = 0.0, np.array(q0, dtype=np.float64)
        self.before = 0.0
        self.u_last = self.u_prev = np.zeros(robot.nv)
        self.first = True

    def clock(self, i: int, t: float, before: float, after: float) -> str | None:
        """The arm's time ``t`` of cycle ``i``, read between the loop's ``before`` and
        ``after`` (its monotonic clock)."""
        if not math.isfinite(t):
            return f"the arm's clock read t = {t!r} s; expected a finite time in seconds"
        if i == 0:
            if abs(t) > self.slack:
                return (
                    f"the arm's clock started at t = {t:.9g} s; expected about 0 (within "
                    f"{self.slack:g} s, {CLOCK_PERIODS} periods): the arm's time counts from "
                    "the run's first read"
                )
        elif t < self.t:
            return (
                f"the arm's clock stepped back from t = {self.t:.9g} s to {t:.9g} s; expected a "
                "time that never decreases"
            )
        elif t - self.t > after - self.before + self.slack:
            return (
                f"the arm's clock jumped from t = {self.t:.9g} s to {t:.9g} s while "
                f"{after - self.before:.6g} s passed on the loop's clock; expected at most "
                f"{self.slack:g} s ({CLOCK_PERIODS} periods) more"
            )
        return None

    def positions(self, t: float, q: Array) -> str | None:
        """The joint positions ``q`` read at ``t`` (after :meth:`clock` passed)."""
        qq = np.asarray(q, dtype=np.float64)
        if qq.shape != (self.robot.nq,) or not math.isfinite(sum(qq.tolist())):
            return (
                f"the arm read joint positions {np.asarray(q).tolist()!r} at t = {t:.6g} s; "
                f"expected {self.robot.nq} finite numbers"
            )
        moved = np.abs(qq - self.q if self.same_size else self.robot.difference(self.q, qq))
        allowed = np.maximum(np.abs(self.u_last), np.abs(self.u_prev)) * (t - self.t)
        allowed += self.tolerance
        if not np.all(moved <= allowed):
            j = int(np.argmax(moved - allowed))
            if self.first:
                return (
                    f"joint {self.names[j]} is at {qq[j]:.6g} at the first read, the scenario "
                    f"starts it at q0 = {self.q[j]:.6g} (tolerance {self.tolerance:g}); move the "
                    "arm to q0, or set [robot] q0 to where it is"
                )
            return (
                f"joint {self.names[j]} moved {moved[j]:.6g} between t = {self.t:.6g} s and "
                f"{t:.6g} s; the last commands allow at most {allowed[j]:.6g} "
                f"({max(abs(self.u_last[j]), abs(self.u_prev[j])):.6g} /s for "
                f"{t - self.t:.6g} s plus the tolerance {self.tolerance:g})"
            )
        if self.idx_q.size:
            x = qq[self.idx_q]
            out = np.flatnonzero((x < self.lower) | (x > self.upper))
            if out.size:
                k = int(out[0])
                return (
                    f"joint {self.names[self.idx_v[k]]} is at {x[k]:.6g} at t = {t:.6g} s, "
                    f"outside its URDF limits [{self.lower[k] + self.tolerance:.6g}, "
                    f"{self.upper[k] - self.tolerance:.6g}] (tolerance {self.tolerance:g})"
                )
        return None

    def passed(self, t: float, q: Array, before: float, command: Array) -> None:
        """Cycle done: its read and the command sent after it."""
        self.t, self.q, self.before = t, q, before
        self.u_prev, self.u_last = self.u_last, command
        self.first = False


def _scalar_joints(robot: Any) -> list[tuple[int, int]]:
    """``(idx_q, idx_v)`` of the joints with one coordinate (the ones with position limits)."""
    return [
        (int(j.idx_q), int(j.idx_v))
        for j in list(robot.model.joints)[1:]
        if j.nq == 1 and j.nv == 1
    ]


class _Signed:
    """A stream's ``h_d``, ``dh_d`` at one time, times the run's sign (``ReferenceTable.one``)."""

    def __init__(self, stream: StreamingReference, sign: float) -> None:
        self.stream, self.sign = stream, sign

    def one(self, t: float) -> tuple[Array, Array]:
        h_d, dh_d = self.stream.sample(t)
        return self.sign * h_d, self.sign * dh_d


class Cycle:
    """One cycle's computation, ``cycle(i, t, q) -> (step, qdot, h_d, flags)``: the offline
    loop's step (:func:`~dqlqr.loop.batch.run_step`, :func:`~dqlqr.loop.batch.joint_stage`)
    with the reference and the law at the arm's time ``t``; ``i`` is the record row of the
    constraint stage. Made (and warmed up) by :func:`run`; public for benchmarks."""

    def __init__(
        self, scenario: Any, controller: Controller, duration: float, period: float, n: int
    ) -> None:
        self.robot = scenario.robot
        self.fk_prev: Array | None = None
        self.controller = controller
        self.pinv = controller.pinv
        self.posture = scenario.posture
        obstacles = list(getattr(scenario, "obstacles", ()))
        self.constraints = None
        if scenario.limits is not None or obstacles:
            # the offline loop's stage, a batch of one with a record row per cycle
            check_start(self.robot, scenario.q0, obstacles)
            self.constraints = ConstraintStage(
                self.robot, scenario.limits, obstacles, 1, n + 1, period
            )
        self.flags = np.zeros(1, dtype=np.int8)
        self.period = period
        self.horizon = float(scenario.horizon)
        self.base = scenario.disturbance
        h0 = self.robot.pose(scenario.q0)
        if self.base is not None:
            h0 = dq.mul(self.base.pose(0.0), h0)
        hd0, dhd0 = scenario.trajectory.sample(0.0)
        self.sign = float(signs.reference_sign(h0[None], hd0, dhd0)[0])
        self.end = min(duration, self.horizon)
        # the reference with the run's sign, as the offline loop records it: sampled ahead, or
        # a stream asked at each cycle's time for what has arrived (a stream behind raises)
        self.stream = (
            scenario.trajectory if isinstance(scenario.trajectory, StreamingReference) else None
        )
        self.reference: Any = (
            _Signed(self.stream, self.sign)
            if self.stream is not None
            else ReferenceTable(scenario.trajectory, self.end, scenario.step, self.sign)
        )
        # a law with state (the rate-penalised LQR): its last command u_(k-1), and the arm's
        # joint command before the run (its ``last_command``, if it has one) for u_(-1)
        self.u_prev = np.zeros(8)
        self.start_qdot: Array | None = None
        # everything computed on first use (the law's slopes, Pinocchio's first call) now,
        # before the loop; then the first pose's sign by the chain product, as offline
        self(n, 0.0, scenario.q0)  # record row n: spare, never part of the trace
        self.fk_prev = None
        self.u_prev = np.zeros(8)
        if self.constraints is not None:
            self.constraints.qdot_prev[:] = 0.0

    def warm(self, t: float, q: Array) -> None:
        """The cycle's step at ``(t, q)``, its result dropped and nothing kept (the constraint
        stage, with its records, not run): the hybrid wait runs it on waking, so that the
        cycle after finds its code and data in the caches again (module docstring, **Wait**)."""
        tc = min(max(t, 0.0), self.end)
        h_d, dh_d = self.reference.one(tc)
        GF, f = self.controller.law_at(tc, h_d, dh_d)
        h_base = None if self.base is None else self.base.pose(tc)
        u_prev = self.u_prev if GF.shape[1] == 24 else None  # read, never advanced here
        run_step(
            self.robot, self.pinv, q, self.fk_prev, hminus_c8(h_d), 1.0, GF, f, h_base, None, u_prev
        )

    def __call__(self, i: int, t: float, q: Array) -> tuple[Any, Array, Array, int]:
        # a last cycle late past the end is asked at the end
        tc = t if 0.0 <= t <= self.end else min(max(t, 0.0), self.end)
        h_d, dh_d = self.reference.one(tc)  # signed: run_step's s is 1
        hc = hminus_c8(h_d)
        GF, f = self.controller.law_at(tc, h_d, dh_d)
        h_base = None if self.base is None else self.base.pose(tc)
        stateful = GF.shape[1] == 24
        if stateful and self.start_qdot is not None:  # u_(-1) = -N qdot of the arm's command
            J = self.robot.pose_and_jacobian(q, side_of=self.fk_prev)[1]
            J = J if h_base is None else dq.hplus(h_base).dot(J)
            self.u_prev, self.start_qdot = -hc.dot(J).dot(self.start_qdot), None
        r = run_step(self.robot, self.pinv, q, self.fk_prev, hc, 1.0, GF, f, h_base, None,
                     self.u_prev if stateful else None)  # fmt: skip
        if stateful:
            self.u_prev = -r.b
        self.fk_prev = r.fk
        if self.posture is None and self.constraints is None:
            return r, r.qdot, h_d, 0
        qdot = joint_stage(
            self.robot, i, q[None], r.qdot[None], r.J[None], r.N[None], r.b[None],
            self.posture, self.constraints, self.flags,
        )[0]  # fmt: skip
        return r, qdot, h_d, int(self.flags[0])


def run(
    scenario: Any,
    arm: Arm,
    *,
    rate: float,
    duration: float,
    controller: Controller | None = None,
    max_missed: int | None = None,
    out: str | os.PathLike[str] | None = None,
    realtime: bool = False,
    wait: str = "hybrid",
    wait_margin: float = HYBRID_MARGIN,
    velocity_limits: bool | None = None,
    position_tolerance: float = POSITION_TOLERANCE,
    on_cycle: Callable[[int, float, Array], None] | None = None,
) -> LiveRun:
    """Run ``scenario``'s controller on ``arm`` at ``rate`` Hz for ``duration`` s (module
    docstring).

    Parameters
    ----------
    scenario
        A :class:`dqlqr.scenario.Scenario`: robot, reference, controller, posture, limits.
    arm
        Anything with ``read``, ``command``, ``stop`` (:mod:`dqlqr.live.arm`).
    rate, duration
        Cycles per second and seconds; ``round(duration * rate) + 1`` cycles, the last at
        ``duration`` (at most the scenario's horizon).
    controller
        Default: the scenario's (an LQR one is planned first, outside the loop).
    max_missed
        End the run after this many consecutive deadline misses (None: never).
    out
        Write the trace there (``.npz``, atomically) at the end, early or not.
    realtime
        Ask for ``SCHED_FIFO`` (reported in ``meta["realtime"]``).
    wait, wait_margin
        How the loop waits for a cycle's start (:data:`WAITS`), and the hybrid wait's margin
        in seconds (spun before the start).
    velocity_limits
        Bound every command by the URDF's velocity limits (scaled as a whole, the direction
        kept); default: the scenario's ``[live] velocity_limits`` (true unless it says false).
    position_tolerance
        Rad (or m): how far a read may be from what the last commands allow, or outside the
        URDF's limits, before the run stops.
    on_cycle
        Called as ``on_cycle(i, t, q)`` after each command (a viewer's hook: keep it cheap).

    Raises
    ------
    InputError
        Before the loop: a rate, duration, max_missed, wait or margin out of range.
    KeyboardInterrupt
        A second Ctrl-C while the controller is made, before the loop (the arm stopped first).
    """
    if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
        raise InputError.about("rate", f"expected cycles per second > 0, got {rate!r}")
    horizon = float(scenario.horizon)
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise InputError.about("duration", f"expected seconds > 0, got {duration!r}")
    if duration > horizon * (1 + 1e-9):
        raise InputError.about(
            "duration",
            f"{duration:g} s is longer than the scenario's horizon {horizon:g} s (the controller "
            "answers only inside it); use --duration <= the horizon or a longer [time] horizon",
        )
    if max_missed is not None and not (isinstance(max_missed, int) and max_missed >= 1):
        raise InputError.about("max_missed", f"expected a whole number >= 1, got {max_missed!r}")
    if wait not in WAITS:
        raise InputError.about(
            "wait", f"expected one of {', '.join(WAITS)}, got {wait!r}", value=wait
        )
    if not (isinstance(wait_margin, int | float) and 0 <= wait_margin < 1):
        raise InputError.about(
            "wait_margin", f"expected seconds in [0, 1), got {wait_margin!r}", value=wait_margin
        )
    if not (math.isfinite(position_tolerance) and position_tolerance > 0):
        raise InputError.about(
            "position_tolerance", f"expected a number > 0 (rad or m), got {position_tolerance!r}"
        )
    bound = scenario.live_velocity_limits if velocity_limits is None else bool(velocity_limits)
    period = 1.0 / float(rate)
    n = round(duration * rate) + 1
    robot = scenario.robot
    nv = robot.nv
    zeros = np.zeros(nv)
    signals = Interrupts()
    with signals.installed():
        try:
            # the controller and the cycle made: a second Ctrl-C here stops the arm too
            ctrl = scenario.controller() if controller is None else controller
            cycle = Cycle(scenario, ctrl, float(duration), period, n)
            last = getattr(arm, "last_command", None)  # the rate law's u_(-1): the arm's
            cycle.start_qdot = None if last is None else np.asarray(last, dtype=np.float64)
            return _loop(
                scenario, arm, cycle, ctrl, signals,
                rate=float(rate), duration=float(duration), n=n, max_missed=max_missed,
                out=out, realtime=realtime, wait=wait, margin=float(wait_margin), bound=bound,
                tolerance=float(position_tolerance), on_cycle=on_cycle,
            )  # fmt: skip
        except BaseException:  # before the loop's own handling, or writing the trace
            if not signals.stopped:
                safe_stop(arm, zeros, zeros, signals)
            raise


def velocity_bound(robot: Any) -> Array:
    """``1 / v_max`` per joint of the URDF's velocity limits (0 where a joint has none: a
    limit not finite or ``<= 0``), so that ``max |qdot| * bound`` is the command's speed
    relative to its limits."""
    v = robot.velocity_limits
    ok = np.isfinite(v) & (v > 0)
    return np.where(ok, 1.0 / np.where(ok, v, 1.0), 0.0)


def _loop(
    scenario: Any,
    arm: Arm,
    cycle: Cycle,
    ctrl: Controller,
    signals: Interrupts,
    *,
    rate: float,
    duration: float,
    n: int,
    max_missed: int | None,
    out: str | os.PathLike[str] | None,
    realtime: bool,
    wait: str,
    margin: float,
    bound: bool,
    tolerance: float,
    on_cycle: Callable[[int, float, Array], None] | None,
) -> LiveRun:
    """The loop of :func:`run`, its safe stop and its trace (inside ``signals``)."""
    period = 1.0 / rate
    robot = scenario.robot
    nq, nv = robot.nq, robot.nv
    rec_t = np.zeros(n)
    rec_q, rec_qdot = np.zeros((n, nq)), np.zeros((n, nv))
    rec_h, rec_hd, rec_e, rec_u = (np.zeros((n, 8)) for _ in range(4))
    rec_smin = np.zeros(n)
    rec_ratio = np.zeros(n)
    rec_flags = np.zeros(n, dtype=np.int8)
    compute = np.zeros(n, dtype=np.int64)
    periods = np.zeros(n, dtype=np.int64)
    lateness = np.zeros(n, dtype=np.int64)
    zeros = np.zeros(nv)
    # the speed relative to the URDF's limits (0 for joints without, or bound = False: then
    # only the command's finiteness is checked)
    inv_vmax = velocity_bound(robot) if bound else np.zeros(nv)
    watch = Watch(robot, scenario.q0, period, tolerance)
    reason: str | None = None
    code = EXIT_OK
    error: BaseException | None = None
    missed = run_of_misses = skipped = scaled = 0
    done = 0
    rt: dict[str, Any] = {}
    clock, ns = time.monotonic, time.perf_counter_ns
    last_command: Array = zeros
    where = "the loop"

    def warm() -> None:  # the hybrid wait's: the step at the last reading, dropped
        cycle.warm(watch.t, watch.q)

    # a non-finite command is refused below, not warned about on the way
    errstate = np.errstate(over="ignore", invalid="ignore")
    with realtime_priority(realtime, rt), no_gc(), errstate, short_switch():
        try:
            try:
                if signals.requested:
                    raise _Stop("interrupted by Ctrl-C (SIGINT) during start-up", EXIT_INTERRUPTED)
                start = clock()
                prev_wake = 0
                slot = 0  # cycle i runs in the slot [start + slot period, + period)
                for i in range(n):
                    if slot >= n:
                        break
                    sched = start + slot * period
                    wake = wait_until(sched, wait, margin, clock, warm)
                    wake_ns = int(wake * 1e9)
                    if signals.requested:
                        raise _Stop("interrupted by Ctrl-C (SIGINT)", EXIT_INTERRUPTED)
                    where = "the arm's read()"
                    t, q = arm.read()
                    after = clock()
                    c0 = ns()
                    where = "the loop"
                    t = float(t)
                    bad = watch.clock(i, t, wake, after) or watch.positions(t, q)
                    if bad is not None:
                        raise _Stop(bad, EXIT_FAILED)
                    where = "the controller"
                    r, qdot, h_d, lim = cycle(i, t, q)
                    where = "the loop"
                    ratio = float(np.max(np.abs(qdot) * inv_vmax))
                    if ratio > 1.0:  # the whole command scaled: every joint within its limit
                        qdot = qdot * (BOUNDED_TO / ratio)
                        scaled += 1
                    # a NaN or an infinity makes the sum one (and the ratio NaN, never > 1)
                    finite = math.isfinite(sum(qdot.tolist()))
                    c1 = ns()  # compute: the checks, the step and the bound; not read/command
                    if not finite:
                        raise _Stop(f"non-finite command at t = {t:.6g} s (not sent)", EXIT_FAILED)
                    where = "the arm's command()"
                    arm.command(qdot)
                    last_command = qdot
                    sent = clock()
                    where = "the loop"
                    rec_t[i] = t
                    rec_q[i] = q
                    watch.passed(t, rec_q[i], wake, qdot)  # our copy: an arm may reuse its q
                    rec_qdot[i] = qdot
                    rec_h[i] = r.h
                    rec_hd[i] = h_d
                    rec_e[i] = r.e
                    np.negative(r.b, out=rec_u[i])
                    rec_smin[i] = r.sigma_min
                    rec_ratio[i] = ratio
                    rec_flags[i] = lim
                    compute[i] = c1 - c0
                    periods[i] = wake_ns - prev_wake if i else 0
                    lateness[i] = int((wake - sched) * 1e9)
                    prev_wake = wake_ns
                    done = i + 1
                    if on_cycle is not None:
                        where = "on_cycle"
                        on_cycle(i, t, q)
                        where = "the loop"
                    deadline = sched + period
                    slot += 1
                    if sent > deadline:
                        missed += 1
                        run_of_misses += 1
                        # the slots the late command overran get no cycle (the next one starts
                        # at the next slot, so the run keeps to its clock): counted, as skipped
                        late_slots = min(int((sent - start) / period) + 1, n) - slot
                        skipped += late_slots
                        slot += late_slots
                        if max_missed is not None and run_of_misses >= max_missed:
                            raise _Stop(
                                f"{run_of_misses} consecutive deadline misses (max_missed = "
                                f"{max_missed}) at t = {t:.6g} s",
                                EXIT_FAILED,
                            )
                    else:
                        run_of_misses = 0
            except _Stop as stop:
                reason, code = stop.reason, stop.code
            except BaseException as exc:  # anything: the arm is stopped below, whatever it was
                reason, code, error = _ended_by(exc, where, signals), _code_of(exc), exc
        except BaseException as exc:  # a second Ctrl-C while the first exception was handled
            reason, code, error = _ended_by(exc, where, signals), _code_of(exc), exc
        safety = safe_stop(arm, zeros, last_command, signals)
        arm_records = _arm_records(arm, done, safety)
    if "stop_error" in safety or "command_error" in safety:
        failed = "; ".join(
            f"the arm's {what} raised {safety[key]}"
            for key, what in (("command_error", "command(zeros)"), ("stop_error", "stop()"))
            if key in safety
        )
        reason = failed if reason is None else f"{reason}; then {failed}"
        code = EXIT_FAILED
    timing = timing_summary(compute[:done], periods[:done], lateness[:done], missed)
    timing["skipped"] = skipped
    timing["wait"] = wait
    timing["wait_margin_us"] = margin * 1e6 if wait == "hybrid" else None
    ratios = rec_ratio[:done]
    safety["velocity"] = {
        "bounded": bound,
        "limits": [float(v) for v in robot.velocity_limits],
        "scaled_cycles": scaled,
        "peak_ratio": float(ratios.max(initial=0.0)),
        "peak_t": float(rec_t[int(np.argmax(ratios))]) if done else None,
        "peak_joint": _fastest(robot, rec_qdot[:done], ratios, bound),
    }
    meta: dict[str, Any] = {
        "robot": robot.spec(),
        "controller": ctrl.describe(),
        "trajectory": scenario.trajectory.describe(),
        "scenario": scenario.name,
        "clock": {"kind": "live", "rate": rate, "period": period, "duration": duration},
        "timing": timing,
        "realtime": rt,
        "safety": safety,
        "reference_sign": cycle.sign,
        "arm": type(arm).__name__,
    }
    records: dict[str, NDArray[Any]] = {
        "compute_ns": compute[:done].copy(),
        "period_ns": periods[:done].copy(),
        "lateness_ns": lateness[:done].copy(),
        "speed_ratio": ratios.copy(),
        **arm_records,
    }
    if cycle.constraints is not None:
        # the active rows worked out after the run, as offline (flags updated in place)
        cycle.constraints.finish(rec_q[:done, None], rec_qdot[:done, None], rec_flags[None, :done])
        meta["constraints"] = cycle.constraints.report(0, rec_flags[:done])
        records.update({k: v[:done].copy() for k, v in cycle.constraints.records(0).items()})
    if reason is not None:
        meta["interrupted"] = reason
    trace = Trace(
        rec_t[:done].copy(),
        rec_q[:done].copy(),
        rec_qdot[:done].copy(),
        rec_h[:done].copy(),
        rec_hd[:done].copy(),
        rec_e[:done].copy(),
        rec_u[:done].copy(),
        rec_smin[:done].copy(),
        meta,
        limit_flags=rec_flags[:done].copy(),
        records=records,
    )
    if done >= 2:
        from dqlqr.metrics import metrics

        trace.meta["metrics"] = metrics(trace)
    written = None
    if out is not None:
        written = Path(out)
        trace.save(written)
    return LiveRun(trace, timing, reason, code, error, written, safety)


class _Stop(Exception):
    """The loop's own reasons to end (a check failed, Ctrl-C, misses): ``reason``, ``code``."""

    def __init__(self, reason: str, code: int) -> None:
        super().__init__(reason)
        self.reason, self.code = reason, code


def _ended_by(exc: BaseException, where: str, signals: Interrupts) -> str:
    if isinstance(exc, KeyboardInterrupt) and signals.count >= 2:
        return f"interrupted by a second Ctrl-C (SIGINT) in {where}"
    return f"{where} raised {_describe(exc)}"


def _code_of(exc: BaseException) -> int:
    return EXIT_INTERRUPTED if isinstance(exc, KeyboardInterrupt) else EXIT_FAILED


def _fastest(robot: Any, qdot: Array, ratios: Array, bound: bool) -> str | None:
    """The joint fastest relative to its limit at the cycle of the peak ratio."""
    if not ratios.size or not ratios.max() > 0:
        return None
    k = int(np.argmax(ratios))
    j = int(np.argmax(np.abs(qdot[k]) * velocity_bound(robot)))
    return str(robot.coordinate_names()[1][j])


def _arm_records(arm: Arm, done: int, safety: dict[str, Any]) -> dict[str, NDArray[Any]]:
    """An arm's own per-read records (its optional ``records()``, asked once after the stop:
    the MuJoCo arm's contacts), the first ``done`` of each; a failure said in ``safety``."""
    get = getattr(arm, "records", None)
    if not callable(get):
        return {}
    try:
        got = {str(k): np.asarray(v) for k, v in dict(get()).items()}
    except Exception as exc:  # a report, not the arm's safety: said, never raised
        safety["records_error"] = _describe(exc)
        return {}
    return {k: v[:done].copy() for k, v in got.items() if v.ndim >= 1 and v.shape[0] >= done}


def safe_stop(arm: Arm, zeros: Array, last: Array, signals: Interrupts) -> dict[str, Any]:
    """The one way every live run ends: ``arm.command(zeros)``, then ``arm.stop()``, each
    attempted whatever the other did (any exception, ``KeyboardInterrupt`` and ``SystemExit``
    too, is recorded, never raised); Ctrl-C is ignored meanwhile. What happened: ``{
    "commanded_zero", "stop_called", "last_command"}`` and ``command_error``, ``stop_error``."""
    signals.stopping = True
    out: dict[str, Any] = {"commanded_zero": False, "stop_called": False}
    try:
        arm.command(zeros)
        out["commanded_zero"] = True
        last = zeros
    except BaseException as exc:
        out["command_error"] = _describe(exc)
    try:
        arm.stop()
        out["stop_called"] = True
    except BaseException as exc:
        out["stop_error"] = _describe(exc)
    out["last_command"] = [float(x) for x in last]
    out["interrupts"] = signals.count
    signals.stopped = True
    return out


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
