"""Issue 30: each member of the LQR family against the nonlinear optimum of its own cost.

Run: ``python benchmarks/study_family_gap.py`` (needs Crocoddyl, ``dqlqr[optimal]``)

The paper's run (3 s at 1 ms, the paper's weights, ``r = 0.001``) with each member (the paper's
LQR, the feed-forward LQR, the rate-penalised LQR with ``W = 1e-5``, both), then FDDP on the real
kinematics, warm-started from the run (:func:`dqlqr.optimality`), the cost including the
member's terms: ``gap = (J_run - J_opt) / J_run``. The table of ``docs/howto/lqr-family.md``.
"""

from __future__ import annotations

import time

import dqlqr
from common import machine, pin_blas
from dqlqr.optimality import optimality

MEMBERS = (
    ("the paper's LQR", None, False),
    ("feed-forward LQR", None, True),
    ("rate-penalised LQR, W = 1e-5", 1e-5, False),
    ("both", 1e-5, True),
)


def main() -> None:
    print(machine(), flush=True)
    base = dqlqr.load_scenario("paper")
    print("| member | run's J | optimum | gap | FDDP iterations | s |")
    print("|---|---|---|---|---|---|")
    with pin_blas():
        for name, rate, ff in MEMBERS:
            scn = base.with_overrides(rate_weight=rate, feedforward=ff)
            t0 = time.perf_counter()
            o = optimality(scn)
            gap = (o.run_cost - o.optimum_cost) / o.run_cost
            print(
                f"| {name} | {o.run_cost:.8f} | {o.optimum_cost:.8f} | {gap:.3%} | "
                f"{o.iterations}{'' if o.converged else ' (not converged)'} | "
                f"{time.perf_counter() - t0:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
