"""Target 4 of issue 6: planning the paper's scenario against the plain ``solve_ivp`` way.

Run: ``python benchmarks/bench_plan.py [--repeats 7]``

The plain way a user solves Eq. (13): ``scipy.integrate.solve_ivp(method="LSODA")`` on the
64 + 8 entries of ``P`` and ``xi``, backwards from ``t_f = 3 s``, the reference ``h_d(t)``,
``dh_d/dt`` evaluated inside the right-hand side (the paper's formulas, numpy), output on the
1 ms grid, the same tolerances as ours (``rtol = 1e-10``, ``atol = 1e-12``). Ours:
``plan(..., solver="euler")`` (the paper's) and ``plan(..., solver="lsoda")``, both with
``r = 0.001``. BLAS on one thread, taking turns, medians. Targets: euler / plain <= 1.0 and
lsoda / plain <= 0.5. The differences in ``P`` between the three are printed too.
"""

from __future__ import annotations

import argparse

import numpy as np

from common import interleaved, machine, med, pin_blas, row, verdict
from dqlqr import dualquat as dq
from dqlqr.lqr import plan
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights

R = 0.001
HORIZON, STEP = 3.0, 0.001


def plain_lsoda(trajectory: PaperTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (13) with solve_ivp on the full 8x8 P and xi, as it reads."""
    from scipy.integrate import solve_ivp

    rinv = np.eye(8) / R

    def q_of(t: float) -> float:
        return float(np.interp(t, [0.0, 0.5, 1.0], [0.001, 0.001, 1.0]))

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        h_d, dh_d = trajectory.sample(t)
        g = dq.mul(dq.conj(h_d), dh_d)
        A = dq.hminus(g)
        c = -g
        P = y[:64].reshape(8, 8)
        xi = y[64:]
        dP = -P @ A - A.T @ P + P @ rinv @ P - q_of(t) * np.eye(8)
        dxi = -A.T @ xi + P @ rinv @ xi - P @ c
        return np.concatenate([dP.ravel(), dxi])

    t = np.arange(round(HORIZON / STEP) + 1) * STEP
    sol = solve_ivp(
        rhs, (HORIZON, 0.0), np.zeros(72), method="LSODA", t_eval=t[::-1], rtol=1e-10, atol=1e-12
    )
    ys = sol.y.T[::-1]
    return ys[:, :64].reshape(-1, 8, 8), ys[:, 64:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    trajectory, weights = PaperTrajectory(), Weights.paper(r=R)
    out: dict[str, np.ndarray] = {}

    with pin_blas():

        def euler() -> None:
            out["euler"] = plan(trajectory, weights, HORIZON, STEP, solver="euler").P

        def lsoda() -> None:
            out["lsoda"] = plan(trajectory, weights, HORIZON, STEP, solver="lsoda").P

        def plain() -> None:
            out["plain"] = plain_lsoda(trajectory)[0]

        times = interleaved({"euler": euler, "lsoda": lsoda, "plain": plain}, args.repeats)

    scale = np.abs(out["plain"]).max()
    r_euler = med([a / b for a, b in zip(times["euler"], times["plain"], strict=True)])
    r_lsoda = med([a / b for a, b in zip(times["lsoda"], times["plain"], strict=True)])
    print(machine())
    print(f"paper's scenario (r = {R:g}, 3 s at 1 ms), {args.repeats} rounds, BLAS 1 thread")
    print(row('dqlqr plan(solver="euler")', med(times["euler"]) * 1e3, "ms"))
    print(row('dqlqr plan(solver="lsoda")', med(times["lsoda"]) * 1e3, "ms"))
    print(
        row("plain solve_ivp LSODA, 64 + 8, reference in the RHS", med(times["plain"]) * 1e3, "ms")
    )
    for name in ("euler", "lsoda"):
        diff = np.abs(out[name] - out["plain"]).max() / scale
        print(f"max |P_{name} - P_plain| / max |P| = {diff:.1e}")
    print(verdict(r_euler, 1.0, "target 4a, euler plan vs plain LSODA"))
    print(verdict(r_lsoda, 0.5, "target 4b, lsoda plan vs plain LSODA"))


if __name__ == "__main__":
    main()
