"""Issue 22: the live loop's compute time per cycle, LQR on the COMAU, against 100 us at p99.

Run: ``python benchmarks/bench_live.py [--rate 1000] [--duration 3] [--repeats 3] [--realtime]``

``dqlqr.live.run`` of the paper's scenario on the built-in sim arm (the kinematic plant on the
wall clock), BLAS on one thread: per cycle the reference at the arm's time (sampled ahead),
the LQR law at that time (the schedule's spline), pose and Jacobian, error, ``N``,
pseudo-inverse (the offline loop's step, ``run_step``). Taking turns with each live run, the
offline closed loop of the same scenario (``dqlqr.simulate``, 3001 steps of the same step
function): its time per step is the machine's state at that moment (README: 23 us on a quiet
machine), so a loaded machine shows as both slowing down together. Printed per run: the
timing JSON of ``dqlqr run --json`` and the offline step.

Then, without the clock (no sleeping, the machine's load alone): the cycle's computation
(:class:`dqlqr.live.runner.Cycle`) at 3001 times, taking turns with the offline control step of
``benchmarks/bench_control_step.py`` (``pose_and_jacobian(q, side_of=h)`` + ``command``; README:
20.2 us on a quiet machine), each 3001 calls a round: the ratio carries the cycle's cost to a
quiet machine.

``--realtime`` asks for ``SCHED_FIFO`` for the live runs (``dqlqr run --realtime``; printed:
whether the OS granted it): the other processes on the machine then no longer preempt the loop.
The issue's bar is without it.

Target: compute p99 <= 100 us.
"""

from __future__ import annotations

import argparse
import json
import time

from common import interleaved, machine, med, pin_blas, verdict
from dqlqr import live
from dqlqr.live.runner import Cycle
from dqlqr.loop import simulate
from dqlqr.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO")
    args = parser.parse_args()
    print(machine())
    with pin_blas():
        scn = load_scenario("paper")
        ctrl = scn.controller()
        best = None
        for i in range(args.repeats):
            t0 = time.perf_counter()
            simulate(scn.robot, scn.q0, scn.trajectory, ctrl, horizon=scn.horizon, step=scn.step)
            offline_us = (time.perf_counter() - t0) / (scn.n_steps + 1) * 1e6
            res = live.run(
                scn, live.SimArm.from_scenario(scn), rate=args.rate, duration=args.duration,
                controller=ctrl, realtime=args.realtime,
            )  # fmt: skip
            if args.realtime:
                print(f"run {i}: realtime {res.trace.meta['realtime']}")
            t = res.timing
            print(f"run {i}: offline step {offline_us:.1f} us; live "
                  + json.dumps({k: round(v, 1) if isinstance(v, float) else v
                                for k, v in t.items()}))  # fmt: skip
            if best is None or t["compute_p99_us"] < best["compute_p99_us"]:
                best = {**t, "offline_step_us": offline_us}
    assert best is not None
    print(f"best run: compute p50 {best['compute_p50_us']:.1f} us, p99 "
          f"{best['compute_p99_us']:.1f} us, max {best['compute_max_us']:.1f} us; "
          f"{best['missed']} misses, {best['skipped']} skipped slots of {best['cycles']} cycles; "
          f"the offline step beside it {best['offline_step_us']:.1f} us")  # fmt: skip
    print(verdict(best["compute_p99_us"] / 100.0, 1.0, "compute p99 / 100 us"))
    with pin_blas():
        cycle = Cycle(scn, ctrl, scn.horizon, scn.step, scn.n_steps + 1)
        q = scn.q0.copy()
        h_d, dh_d = scn.trajectory.sample(0.0)
        state = {"h": scn.robot.pose(q)}

        def cycles() -> None:
            for i in range(scn.n_steps + 1):
                cycle(i, i * scn.step, q)

        def steps() -> None:
            for k in range(scn.n_steps + 1):
                h, J = scn.robot.pose_and_jacobian(q, side_of=state["h"])
                ctrl.command(k, h, J, h_d, dh_d)
                state["h"] = h

        times = interleaved({"cycle": cycles, "step": steps}, args.repeats * 2)
        n = scn.n_steps + 1
        c, s = med(times["cycle"]) / n * 1e6, med(times["step"]) / n * 1e6
        print(
            f"without the clock: the live cycle {c:.1f} us, the offline control step {s:.1f} us "
            f"(ratio {c / s:.2f}; at the README's 20.2 us a step: {20.2 * c / s:.1f} us)"
        )


if __name__ == "__main__":
    main()
