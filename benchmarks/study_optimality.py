"""Issue 16's study: how far from the nonlinear optimum of the same cost are the paper's runs,
and where the gap grows (starts further away, faster references).

Run: ``python benchmarks/study_optimality.py [--step 0.001] [--part paper,starts,speed]``

- ``paper``: the paper scenario with its five controllers (LQR r = 0.1, 0.05, 0.001; K, K+FF
  k = 10), each scored with its own weights (K and K+FF with the scenario's, r = 0.001).
- ``starts``: LQR r = 0.001 from starts further away: theta0 with the base joint turned by
  ``a`` rad (the tool swings round the base, away from the reference's start).
- ``speed``: LQR r = 0.001 on the paper's reference played ``s`` times faster,
  ``h_d(t) -> h_d(s t)``, ``dh_d/dt -> s dh_d/dt(s t)``.

Every solve is FDDP warm-started from the run, ``eps`` = the default. Prints Markdown tables
(the README's). BLAS on one thread.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np

import dqlqr
from common import pin_blas
from dqlqr import dualquat as dq
from dqlqr.trajectory import FunctionTrajectory, PaperTrajectory

HEADER = (
    "| run | J run | J optimum | gap | Err. run / opt. | Vel. run / opt. | iterations | s |\n"
    "|---|---|---|---|---|---|---|---|"
)


def line(label: str, res: Any) -> str:
    j = res.to_json()
    run, opt = j["run"], j["optimum"]
    conv = "" if opt["converged"] else " (NOT converged)"
    return (
        f"| {label} | {run['cost']:.6g} | {opt['cost']:.6g} | {100 * j['gap']:.3g}% | "
        f"{run['error']:.4f} / {opt['error']:.4f} | {run['velocity']:.3f} / "
        f"{opt['velocity']:.3f} | {opt['iterations']}{conv} | {j['seconds']:.2f} |"
    )


def faster(s: float) -> FunctionTrajectory:
    paper = PaperTrajectory()
    return FunctionTrajectory(
        lambda t: paper.sample(s * t)[0],
        lambda t: s * paper.sample(s * t)[1],
        name=f"paper x{s:g}",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.001)
    parser.add_argument("--part", default="paper,starts,speed")
    args = parser.parse_args()
    parts = args.part.split(",")
    base = dqlqr.load_scenario("paper").with_overrides(step=args.step)
    print(f"grid: {base.n_steps} steps of {base.step:g} s\n")
    with pin_blas():
        if "paper" in parts:
            print(HEADER)
            for label, kw in (
                ("LQR r = 0.1", {"r": 0.1}),
                ("LQR r = 0.05", {"r": 0.05}),
                ("LQR r = 0.001", {"r": 0.001}),
                ("K k = 10", {"controller": "k"}),
                ("K+FF k = 10", {"controller": "kff"}),
            ):
                print(line(label, dqlqr.optimality(base.with_overrides(**kw))), flush=True)
            print()
        if "starts" in parts:
            print(HEADER.replace("| run |", "| start (distance, angle) |"))
            hd0 = base.trajectory.sample(0.0)[0]
            for a in (0.0, 0.5, 1.0, 1.5):
                q0 = base.q0 + np.array([a, 0, 0, 0, 0, 0])
                h0 = base.robot.pose(q0)
                dist = float(np.linalg.norm(dq.translation(h0) - dq.translation(hd0)))
                ang = float(2 * np.degrees(np.arccos(min(1.0, abs(h0[:4] @ hd0[:4])))))
                scn = dataclasses.replace(base, q0=q0)
                label = f"theta1 + {a:g} rad ({dist:.2f} m, {ang:.0f} deg)"
                print(line(label, dqlqr.optimality(scn)), flush=True)
            print()
        if "speed" in parts:
            print(HEADER.replace("| run |", "| reference speed |"))
            for s in (1.0, 1.5, 2.0, 3.0):
                scn = dataclasses.replace(base, trajectory=faster(s))
                print(line(f"x {s:g}", dqlqr.optimality(scn)), flush=True)


if __name__ == "__main__":
    main()
