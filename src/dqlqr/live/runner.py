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

**Safety.** The run ends early, and safely, on Ctrl-C (SIGINT: the first sets a flag the loop
checks every cycle, so a step is never cut in the middle; a second one raises), an exception
from the arm (or the controller), a non-finite command (never sent), or ``max_missed``
consecutive deadline misses. Then, as at a normal end: ``arm.command(zeros)``, ``arm.stop()``,
and the trace recorded so far is written (``out``, atomically) with ``meta["interrupted"]``
the reason. :class:`LiveRun` says what happened; its ``exit_code`` is 0, 130 (Ctrl-C) or 1.

**Real-time hygiene.** No garbage collection inside the loop (``gc.collect``, ``gc.freeze``,
``gc.disable``; restored after), the records preallocated, the reference sampled ahead
(:class:`~dqlqr.live.reference.ReferenceTable`: ``h_d`` and ``dh_d`` at the time by one
product, with the run's sign), the LQR law at the time by one product
(:class:`~dqlqr.planner.spline.ScheduleSpline`), and optionally the real-time scheduler
(``SCHED_FIFO``) where the OS allows it (``meta["realtime"]`` says whether it was granted, and
why not). The wait is a sleep to ``spin`` seconds before the start, then a spin on the clock.
numpy still allocates a few small arrays per cycle, its results (``np.dot`` into a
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


@contextlib.contextmanager
def sigint_flag(flag: list[bool]) -> Iterator[None]:
    """The first SIGINT sets ``flag[0]``; a second raises KeyboardInterrupt. Restored after."""

    def handler(signum: int, frame: FrameType | None) -> None:
        if flag[0]:
            raise KeyboardInterrupt
        flag[0] = True

    try:
        old = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: Ctrl-C stays what it was
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def wait_until(target: float, spin: float, clock: Callable[[], float] = time.monotonic) -> float:
    """Sleep until ``spin`` s before ``target`` (monotonic), spin to it; the time of waking."""
    now = clock()
    if target - now > spin:
        time.sleep(target - now - spin)
    now = clock()
    while now < target:
        now = clock()
    return now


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
        # the reference and its H8-(h_d) C8 with the run's sign, as the offline loop records it
        self.reference = ReferenceTable(
            scenario.trajectory, min(duration, self.horizon), scenario.step, self.sign
        )
        self.end = min(duration, self.horizon)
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
    spin: float = 2e-4,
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
    spin
        Seconds before a cycle's start spent spinning on the clock instead of sleeping.
    on_cycle
        Called as ``on_cycle(i, t, q)`` after each command (a viewer's hook: keep it cheap).

    Raises
    ------
    InputError
        Before the loop: a rate, duration or max_missed out of range.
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
    ctrl = scenario.controller() if controller is None else controller
    period = 1.0 / float(rate)
    n = round(duration * rate) + 1
    cycle = Cycle(scenario, ctrl, float(duration), period, n)
    last = getattr(arm, "last_command", None)  # the rate law's u_(-1), from the arm's command
    cycle.start_qdot = None if last is None else np.asarray(last, dtype=np.float64)
    robot = scenario.robot
    nq, nv = robot.nq, robot.nv
    rec_t = np.zeros(n)
    rec_q, rec_qdot = np.zeros((n, nq)), np.zeros((n, nv))
    rec_h, rec_hd, rec_e, rec_u = (np.zeros((n, 8)) for _ in range(4))
    rec_smin = np.zeros(n)
    rec_flags = np.zeros(n, dtype=np.int8)
    compute = np.zeros(n, dtype=np.int64)
    periods = np.zeros(n, dtype=np.int64)
    lateness = np.zeros(n, dtype=np.int64)
    zeros = np.zeros(nv)
    flag = [False]
    reason: str | None = None
    code = EXIT_OK
    error: BaseException | None = None
    missed = run_of_misses = skipped = 0
    done = 0
    rt: dict[str, Any] = {}
    clock, ns = time.monotonic, time.perf_counter_ns
    last_command: Array = zeros
    # a non-finite command is refused below, not warned about on the way
    errstate = np.errstate(over="ignore", invalid="ignore")
    with sigint_flag(flag), realtime_priority(realtime, rt), no_gc(), errstate, short_switch():
        start = clock()
        prev_wake = 0
        slot = 0  # cycle i runs in the slot [start + slot period, + period)
        for i in range(n):
            if slot >= n:
                break
            sched = start + slot * period
            wake = wait_until(sched, spin, clock)
            wake_ns = int(wake * 1e9)
            if flag[0]:
                reason, code = "interrupted by Ctrl-C (SIGINT)", EXIT_INTERRUPTED
                break
            try:
                t, q = arm.read()
            except Exception as exc:  # the arm's failure ends the run safely
                reason, code, error = f"the arm's read() raised {_describe(exc)}", EXIT_FAILED, exc
                break
            c0 = ns()
            try:
                r, qdot, h_d, lim = cycle(i, float(t), q)
            except Exception as exc:
                reason, code, error = f"the controller raised {_describe(exc)}", EXIT_FAILED, exc
                break
            finite = math.isfinite(sum(qdot.tolist()))  # a NaN or an infinity makes it one
            c1 = ns()  # compute: the cycle's step and the command's check, all but read/command
            if not finite:
                reason = f"non-finite command at t = {float(t):.6g} s (not sent)"
                code = EXIT_FAILED
                break
            try:
                arm.command(qdot)
            except Exception as exc:
                reason = f"the arm's command() raised {_describe(exc)}"
                code, error = EXIT_FAILED, exc
                break
            last_command = qdot
            sent = clock()
            rec_t[i] = t
            rec_q[i] = q
            rec_qdot[i] = qdot
            rec_h[i] = r.h
            rec_hd[i] = h_d
            rec_e[i] = r.e
            np.negative(r.b, out=rec_u[i])
            rec_smin[i] = r.sigma_min
            rec_flags[i] = lim
            compute[i] = c1 - c0
            periods[i] = wake_ns - prev_wake if i else 0
            lateness[i] = int((wake - sched) * 1e9)
            prev_wake = wake_ns
            done = i + 1
            if on_cycle is not None:
                on_cycle(i, float(t), q)
            deadline = sched + period
            slot += 1
            if sent > deadline:
                missed += 1
                run_of_misses += 1
                # the slots the late command overran get no cycle (the next one starts at the
                # next slot, so the run keeps to its clock): counted, as skipped
                late_slots = min(int((sent - start) / period) + 1, n) - slot
                skipped += late_slots
                slot += late_slots
                if max_missed is not None and run_of_misses >= max_missed:
                    reason = (
                        f"{run_of_misses} consecutive deadline misses (max_missed = {max_missed})"
                        f" at t = {float(t):.6g} s"
                    )
                    code = EXIT_FAILED
                    break
            else:
                run_of_misses = 0
        safety = _stop(arm, zeros, last_command)
    timing = timing_summary(compute[:done], periods[:done], lateness[:done], missed)
    timing["skipped"] = skipped
    meta: dict[str, Any] = {
        "robot": robot.spec(),
        "controller": ctrl.describe(),
        "trajectory": scenario.trajectory.describe(),
        "scenario": scenario.name,
        "clock": {"kind": "live", "rate": float(rate), "period": period, "duration": duration},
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


def _stop(arm: Arm, zeros: Array, last: Array) -> dict[str, Any]:
    """Command zero, then ``stop()``; each attempted whatever the other did. What happened."""
    out: dict[str, Any] = {"commanded_zero": False, "stop_called": False}
    try:
        arm.command(zeros)
        out["commanded_zero"] = True
        last = zeros
    except Exception as exc:
        out["command_error"] = _describe(exc)
    try:
        arm.stop()
        out["stop_called"] = True
    except Exception as exc:
        out["stop_error"] = _describe(exc)
    out["last_command"] = [float(x) for x in last]
    return out


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
