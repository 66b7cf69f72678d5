"""Issues 22 and 34: the live loop's compute time per cycle, and the wait between cycles.

Run: ``python benchmarks/bench_live.py [--rate 1000] [--duration 3] [--rounds 3] [--realtime]
[--margins 0.2,0.3,0.5,0.7]``

``dqlqr.live.run`` of the paper's scenario (LQR on the COMAU) on the built-in sim arm (the
kinematic plant on the wall clock), BLAS on one thread, once per wait policy a round, the
policies taking turns in one process (``--rounds`` rounds): ``sleep`` (``time.sleep`` to each
cycle's start), ``spin`` (read the clock until it), and ``hybrid`` (sleep to a margin before the
start, spin the rest) at each of ``--margins`` (ms). Per policy, the median over the rounds of
each run's compute p50 and p99 (after ``read`` returns to before ``command``), period p50 and
p99, deadline misses and skipped slots, the Err. of the run (Table I's error integral: the same
law at the same times whatever the wait, to the clock's noise), and the CPU the run took
(``time.process_time`` over the wall time: 1.0 is a core busy all the run).

Issue 34's bar: the default (``hybrid`` at ``dqlqr.live.runner.HYBRID_MARGIN``) has a compute
p99 at most 0.6 times ``sleep``'s and at most ``sleep``'s misses, its Err. within 1% of it.

Then, without the clock (no waiting, the machine's load alone): the cycle's computation
(:class:`dqlqr.live.runner.Cycle`) at 3001 times, taking turns with the offline control step of
``benchmarks/bench_control_step.py`` (README: 20.2 us on a quiet machine): the ratio carries
the cycle's cost to a quiet machine (issue 22).
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

from common import interleaved, machine, med, pin_blas, verdict
from dqlqr import live
from dqlqr.live.runner import HYBRID_MARGIN, Cycle
from dqlqr.scenario import load_scenario

KEYS = ("compute_p50_us", "compute_p99_us", "period_p50_us", "period_p99_us", "missed", "skipped")


def one_run(scn: Any, ctrl: Any, args: argparse.Namespace, wait: str, margin: float) -> dict:
    cpu0, wall0 = time.process_time(), time.perf_counter()
    res = live.run(
        scn, live.SimArm.from_scenario(scn), rate=args.rate, duration=args.duration,
        controller=ctrl, realtime=args.realtime, wait=wait, wait_margin=margin,
    )  # fmt: skip
    cpu = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
    assert res.exit_code == 0, res.interrupted
    return {
        **{k: res.timing[k] for k in KEYS},
        "error": res.trace.meta["metrics"]["error"],
        "cpu": cpu,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--margins", default="0.2,0.3,0.5,0.7", help="hybrid margins, ms")
    parser.add_argument("--realtime", action="store_true", help="ask for SCHED_FIFO")
    args = parser.parse_args()
    print(machine())
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} (1, 5 min)")
    policies = {"sleep": ("sleep", 0.0), "spin": ("spin", 0.0)}
    for ms in (float(x) for x in args.margins.split(",")):
        policies[f"hybrid {ms:g} ms"] = ("hybrid", ms * 1e-3)
    default = f"hybrid {HYBRID_MARGIN * 1e3:g} ms"
    if default not in policies:
        policies[default] = ("hybrid", HYBRID_MARGIN)
    with pin_blas():
        scn = load_scenario("paper")
        ctrl = scn.controller()
        runs: dict[str, list[dict]] = {name: [] for name in policies}
        for r in range(args.rounds):
            for name, (wait, margin) in policies.items():
                runs[name].append(one_run(scn, ctrl, args, wait, margin))
            print(f"round {r + 1} of {args.rounds} done, load {os.getloadavg()[0]:.2f}")
    table = {name: {k: med([x[k] for x in rs]) for k in rs[0]} for name, rs in runs.items()}
    print(
        f"\n{args.rate:g} Hz, {args.duration:g} s a run, median of {args.rounds} rounds "
        f"(policies taking turns); default: {default}"
    )
    print(
        "| wait | compute p50 / p99 (us) | period p50 / p99 (us) | misses | skipped | Err. | CPU |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, t in table.items():
        print(
            f"| {name}{' (default)' if name == default else ''} | {t['compute_p50_us']:.0f} / "
            f"{t['compute_p99_us']:.0f} | {t['period_p50_us']:.0f} / {t['period_p99_us']:.0f} | "
            f"{t['missed']:.0f} | {t['skipped']:.0f} | {t['error']:.6f} | {t['cpu']:.2f} |"
        )
    d, s = table[default], table["sleep"]
    print(verdict(d["compute_p99_us"] / s["compute_p99_us"], 0.6, "default / sleep compute p99"))
    print(
        f"misses: default {d['missed']:.0f}, sleep {s['missed']:.0f} "
        f"({'PASS' if d['missed'] <= s['missed'] else 'FAIL'}: at most sleep's)"
    )
    print(f"Err.: default / sleep {d['error'] / s['error']:.5f} (within 1%)")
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

        times = interleaved({"cycle": cycles, "step": steps}, args.rounds * 2)
        n = scn.n_steps + 1
        c, st = med(times["cycle"]) / n * 1e6, med(times["step"]) / n * 1e6
        print(
            f"without the clock: the live cycle {c:.1f} us, the offline control step {st:.1f} us "
            f"(ratio {c / st:.2f}; at the README's 20.2 us a step: {20.2 * c / st:.1f} us)"
        )
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
