"""Issue 13's numbers: Table I under each reading, and the 10 ms grid's stability margins.

Run: ``python benchmarks/table_i_readings.py`` (about 10 s; ``--no-peer`` skips DQ Robotics).

1. ``dqlqr.paper.rows`` under the default 10 ms reading (K+FF from ``h_d``, ``rk4``) and its
   variations: ``lsoda``, the Euler finite difference, the literal ``h*`` feed-forward, steps of
   8 and 12 ms, and the first (1 ms) reading; the largest difference from Table I of each.
2. The text's remark: K+FF's Vel. and Acc. against the LQR r = 0.001's ("25% and 250%").
3. The stability limits the code checks, on the 10 ms grid: ``step * 2 sqrt(lambda_max(Q R^-1))``
   (Euler < 2, rk4 < 2.785, :mod:`dqlqr.planner.stiffness`), ``step * k`` and
   ``step * max_t lambda_max(R^-1 P)`` (< 2, the sampled closed loop).
4. A second method: the five closed loops written against DQ Robotics' kinematics (its COMAU,
   its reference from DQ objects, ``numpy.linalg.pinv``, forward Euler), the LQR columns playing
   dqlqr's ``rk4`` schedules, and the three rows computed here from the recorded ``e`` and
   ``u`` with the formulas of the issue, not with :func:`dqlqr.metrics.metrics`.
5. Neighbours of the Acc. definition on the default run, none as close: with the final sample
   ``u_N``, with the jump from rest at ``t = 0``, the vector ``tau sum ||u_k - u_{k-1}||``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common import machine, pin_blas
from dqlqr import paper
from dqlqr.planner.stiffness import max_feedback_gain, riccati_rate
from dqlqr.robot import load_robot
from dqlqr.weights import Weights
from dqrobotics_peer import peer_rows

KEYS = ("error", "velocity", "acceleration")
NAMES = {"error": "Err.", "velocity": "Vel.", "acceleration": "Acc."}


def worst(rows: list[dict]) -> dict[str, float]:
    """The largest |relative difference| from Table I of each row."""
    return {k: max(abs(r["relative_difference"][k]) for r in rows) for k in KEYS}


def readings(robot) -> dict[str, list[dict]]:
    out = {}
    variants = {
        "10 ms, h_d FF, rk4 (default)": {},
        "10 ms, h_d FF, lsoda": {"solver": "lsoda"},
        "10 ms, h_d FF, euler": {"solver": "euler"},
        "10 ms, h* FF (literal), rk4": {"feedforward": "current"},
        "8 ms, h_d FF, rk4": {"step": 0.008},
        "12 ms, h_d FF, rk4": {"step": 0.012},
        "1 ms, h* FF, euler (first reading)": {"step": 0.001, "feedforward": "current"},
        "1 ms, h_d FF, euler": {"step": 0.001},
    }
    for name, kw in variants.items():
        out[name] = paper.rows(paper.run(robot=robot, **kw))
    return out


def acc_neighbours(traces) -> dict[str, list[float]]:
    """Item 5: relative differences from Table I's Acc. of definitions next to the issue's."""

    def variation(tr, *, final: bool = False, rest: bool = False, vector: bool = False):
        u = tr.u if final else tr.u[:-1]
        if vector:
            return tr.step * np.linalg.norm(np.diff(u, axis=0), axis=1).sum()
        speed = np.linalg.norm(u, axis=1)
        return tr.step * np.abs(np.diff(speed, prepend=0.0 if rest else speed[0])).sum()

    variants = {
        "tau sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| |": {},
        "  the same up to k = N": {"final": True},
        "  the same with the jump from rest": {"rest": True},
        "tau sum_{k=1}^{N-1} ||u_k - u_{k-1}||": {"vector": True},
    }
    return {
        name: [
            variation(tr, **kw) / paper.TABLE_I[(c.controller, c.gain)]["acceleration"] - 1
            for c, tr in traces.items()
        ]
        for name, kw in variants.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-peer", action="store_true", help="Skip the DQ Robotics loops.")
    args = parser.parse_args()
    with pin_blas():
        robot = load_robot("comau_smart_six")
        start = time.perf_counter()
        paper.rows(paper.run(robot=robot))
        wall = time.perf_counter() - start
        table = readings(robot)
        neighbours = acc_neighbours(paper.run(robot=robot))
        peer = None if args.no_peer else peer_rows(robot)

    print(machine())
    print(f"dqlqr.paper.rows(paper.run()) (the 10 ms reading): {wall:.3f} s wall, one run\n")
    print("1. Largest |difference| from Table I, by reading")
    print(f"{'reading':40s}{'Err.':>8s}{'Vel.':>8s}{'Acc.':>8s}")
    for name, rows in table.items():
        w = worst(rows)
        print(f"{name:40s}" + "".join(f"{100 * w[k]:7.1f}%" for k in KEYS))
    default = table["10 ms, h_d FF, rk4 (default)"]
    print("\n   the default reading, ours / paper (difference)")
    for k in KEYS:
        cells = [
            f"{r[k]:.4f} / {r['paper'][k]:.3f} ({100 * r['relative_difference'][k]:+.1f}%)"
            for r in default
        ]
        print(f"   {NAMES[k]} " + " | ".join(cells))

    by = {r["label"]: r for r in default}
    lqr, kff = by["LQR r=0.001"], by["K+FF k=10"]
    pub_lqr, pub_kff = lqr["paper"], kff["paper"]
    print("\n2. K+FF against LQR r = 0.001 (the text: 25% and 250% larger)")
    for k in ("velocity", "acceleration"):
        ours = kff[k] / lqr[k] - 1
        theirs = pub_kff[k] / pub_lqr[k] - 1
        print(f"   {NAMES[k]} ours {100 * ours:+.0f}%, Table I's {100 * theirs:+.0f}%")

    step = paper.STEP
    print(f"\n3. Stability limits on the {1000 * step:g} ms grid (the code refuses >= the limit)")
    for r, ctrl in zip(
        paper.R_VALUES, paper.controllers_for(paper.CASES[:3], step=step), strict=True
    ):
        rate, _, _ = riccati_rate(Weights.paper(r=r), paper.HORIZON)
        gain, where = max_feedback_gain(ctrl.schedule)
        print(
            f"   LQR r={r:g}: Riccati step*rate = {step * rate:.3f} (euler < 2, rk4 < 2.785); "
            f"step*lambda_max(R^-1 P) = {step * gain:.3f} at t = {where:g} s (< 2)"
        )
    print(f"   K, K+FF k={paper.K_GAIN:g}: step*k = {step * paper.K_GAIN:.3f} (< 2)")

    if peer is not None:
        print("\n4. Second method (DQ Robotics kinematics, rows computed here), 10 ms reading")
        for row_peer, row_ours in zip(peer, default, strict=True):
            cells = " ".join(
                f"{NAMES[k]} {row_peer[k]:.4f} ({100 * row_peer['relative_difference'][k]:+.1f}%,"
                f" ours {row_peer[k] / row_ours[k] - 1:+.1e})"
                for k in KEYS
            )
            print(f"   {row_peer['label']:12s} {cells}")

    print("\n5. Acc. definitions next to the issue's, difference from Table I by column")
    for name, diffs in neighbours.items():
        print(f"   {name:48s}" + "".join(f"{100 * d:+8.1f}%" for d in diffs))


if __name__ == "__main__":
    main()
