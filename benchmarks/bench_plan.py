"""Planning the paper's scenario against the plain ``solve_ivp`` way, at two tolerance pairs.

Run: ``python benchmarks/bench_plan.py [--repeats 7]``

The plain way a user solves Eq. (13) (issue 10, point 5): ``scipy.integrate.solve_ivp(method=
"LSODA")`` on the 64 + 8 entries of ``P`` and ``xi``, backwards from ``t_f = 3 s``, output on
the 1 ms grid; the right-hand side evaluates the paper's closed-form reference ``h_d(t)`` and a
central difference of it for ``dh_d/dt`` and builds ``A``, ``c`` with numpy. Ours:
``plan(..., solver="lsoda")`` with the same tolerances, both with ``r = 0.001``; once at
``rtol = 1e-8, atol = 1e-10`` and once at ``rtol = 1e-10, atol = 1e-12``, the ratios side by
side. ``plan(..., solver="euler")`` (the paper's) is timed against the plain solve at the tight
pair (issue 6, target 4a). BLAS on one thread, taking turns, medians. Targets: lsoda / plain
<= 0.5 at both pairs, euler / plain <= 1.0.

Accuracy: ``P`` and ``xi`` of ours and of the plain solve against a tight reference solve
(``solve_ivp`` LSODA at ``rtol = 1e-13``, ``atol = 1e-16`` on the full 72 unknowns, the exact
derivative of the reference, restarted at the knots of ``Q``: the tests' ``full_solve`` of
``tests/riccati_reference.py``), as the largest error relative to
``max |P|`` and ``max |xi|``; "exact" is that solve at the pair's tolerances (the plain solve
with the exact ``dh_d``, not timed). The central difference moves the plain solve's error by up
to a factor 2 either way as ``DELTA`` changes (the step sequence changes): compare ours with
"exact" to see what the tolerances alone give.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from common import interleaved, machine, med, pin_blas, row, verdict
from dqlqr import dualquat as dq
from dqlqr.planner import plan
from dqlqr.trajectory import PaperTrajectory
from dqlqr.weights import Weights
from riccati_reference import full_solve

R = 0.001
HORIZON, STEP = 3.0, 0.001
TOLERANCES = ((1e-8, 1e-10), (1e-10, 1e-12))
#: The central difference's half-width (s): about the cube root of the machine epsilon, which
#: balances its truncation error (delta^2 / 6 |h'''|) against rounding (eps / delta).
DELTA = 6e-6


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Hamilton product of two quaternions ``[w, x, y, z]``, as a user writes it."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ]
    )


def hminus4(q: np.ndarray) -> np.ndarray:
    """``vec(p q) = H4-(q) vec p``."""
    q0, q1, q2, q3 = q
    return np.array([[q0, -q1, -q2, -q3], [q1, q0, q3, -q2], [q2, -q3, q0, q1], [q3, q2, -q1, q0]])


def reference_pose(t: float) -> np.ndarray:
    """The paper's ``h_d(t) = r_d + eps (1/2) t_d r_d`` from its formulas (Section IV)."""
    ct, st = math.cos(math.pi * t), math.sin(math.pi * t)
    td = np.array([0.0, 0.99707 + 0.1 * ct, 0.1 + 0.1 * ct, 1.075 + 0.1 * st])
    half = 0.5 * (0.25 * st + math.pi)
    v = np.array([ct, st, st - 2.0])
    n = v / np.linalg.norm(v)
    r = np.concatenate([[math.cos(half)], math.sin(half) * n])
    return np.concatenate([r, 0.5 * quat_mul(td, r)])


def plain_lsoda(rtol: float, atol: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (13) with solve_ivp on the full 8x8 P and xi, as it reads."""
    from scipy.integrate import solve_ivp

    rinv = np.eye(8) / R
    conj = np.array([1.0, -1, -1, -1, 1, -1, -1, -1])

    def q_of(t: float) -> float:
        return float(np.interp(t, [0.0, 0.5, 1.0], [0.001, 0.001, 1.0]))

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        h_d = reference_pose(t)
        dh_d = (reference_pose(t + DELTA) - reference_pose(t - DELTA)) / (2 * DELTA)
        hs = conj * h_d
        g = np.concatenate(
            [quat_mul(hs[:4], dh_d[:4]), quat_mul(hs[:4], dh_d[4:]) + quat_mul(hs[4:], dh_d[:4])]
        )
        A = np.zeros((8, 8))
        A[:4, :4] = A[4:, 4:] = hminus4(g[:4])
        A[4:, :4] = hminus4(g[4:])
        c = -g
        P = y[:64].reshape(8, 8)
        xi = y[64:]
        dP = -P @ A - A.T @ P + P @ rinv @ P - q_of(t) * np.eye(8)
        dxi = -A.T @ xi + P @ rinv @ xi - P @ c
        return np.concatenate([dP.ravel(), dxi])

    t = np.arange(round(HORIZON / STEP) + 1) * STEP
    sol = solve_ivp(
        rhs, (HORIZON, 0.0), np.zeros(72), method="LSODA", t_eval=t[::-1], rtol=rtol, atol=atol
    )
    ys = sol.y.T[::-1]
    return ys[:, :64].reshape(-1, 8, 8), ys[:, 64:]


def check_plain_model(trajectory: PaperTrajectory) -> None:
    """Raise unless the plain solve's reference and ``H8-`` are ours (before timing anything)."""
    for t in np.linspace(0.0, HORIZON, 31):
        h_d, dh_d = trajectory.sample(t)
        central = (reference_pose(t + DELTA) - reference_pose(t - DELTA)) / (2 * DELTA)
        if np.abs(reference_pose(t) - h_d).max() > 1e-15 or np.abs(central - dh_d).max() > 1e-9:
            raise SystemExit(f"the plain solve's reference differs from PaperTrajectory at t = {t}")
    g = np.arange(1.0, 9.0)
    ours = dq.hminus(g)
    if not (
        np.array_equal(ours[:4, :4], hminus4(g[:4]))
        and np.array_equal(ours[4:, :4], hminus4(g[4:]))
    ):
        raise SystemExit("the plain solve's H4- differs from dqlqr.dualquat.hminus")


def errors(P: np.ndarray, xi: np.ndarray, ref: tuple[np.ndarray, np.ndarray]) -> str:
    """``P`` and ``xi`` errors relative to the reference's largest entries."""
    e_p = np.abs(P - ref[0]).max() / np.abs(ref[0]).max()
    e_x = np.abs(xi - ref[1]).max() / np.abs(ref[1]).max()
    return f"P {e_p:.2e}, xi {e_x:.2e}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    trajectory, weights = PaperTrajectory(), Weights.paper(r=R)
    check_plain_model(trajectory)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    fns = {}

    def ours(rtol: float, atol: float) -> None:
        sch = plan(trajectory, weights, HORIZON, STEP, solver="lsoda", rtol=rtol, atol=atol)
        out[f"lsoda {rtol:g}"] = (sch.P, sch.xi)

    def plain(rtol: float, atol: float) -> None:
        out[f"plain {rtol:g}"] = plain_lsoda(rtol, atol)

    def euler() -> None:
        sch = plan(trajectory, weights, HORIZON, STEP, solver="euler")
        out["euler"] = (sch.P, sch.xi)

    for rtol, atol in TOLERANCES:
        fns[f"lsoda {rtol:g}"] = lambda rtol=rtol, atol=atol: ours(rtol, atol)
        fns[f"plain {rtol:g}"] = lambda rtol=rtol, atol=atol: plain(rtol, atol)
    fns["euler"] = euler
    with pin_blas():
        times = interleaved(fns, args.repeats)
        ref = full_solve(weights, HORIZON, STEP, 1e-13, 1e-16, trajectory)
        for rtol, atol in TOLERANCES:
            out[f"exact {rtol:g}"] = full_solve(weights, HORIZON, STEP, rtol, atol, trajectory)

    def ratio(a: str, b: str) -> float:
        return med([x / y for x, y in zip(times[a], times[b], strict=True)])

    print(machine())
    print(f"paper's scenario (r = {R:g}, 3 s at 1 ms), {args.repeats} rounds, BLAS 1 thread")
    print(f"{'':44s}" + "".join(f"{f'rtol {r:g}, atol {a:g}':>28s}" for r, a in TOLERANCES))
    label = 'dqlqr plan(solver="lsoda") (ms)'
    line = f"{label:44s}"
    line += "".join(f"{med(times[f'lsoda {r:g}']) * 1e3:28.1f}" for r, _ in TOLERANCES)
    print(line)
    line = f"{'plain solve_ivp LSODA, 64 + 8 (ms)':44s}"
    line += "".join(f"{med(times[f'plain {r:g}']) * 1e3:28.1f}" for r, _ in TOLERANCES)
    print(line)
    line = f"{'ratio lsoda / plain (median of rounds)':44s}"
    line += "".join(f"{ratio(f'lsoda {r:g}', f'plain {r:g}'):28.3f}" for r, _ in TOLERANCES)
    print(line)
    for who in ("lsoda", "plain", "exact"):
        line = f"{f'error of {who} vs rtol 1e-13 reference':44s}"
        line += "".join(f"{errors(*out[f'{who} {r:g}'], ref):>28s}" for r, _ in TOLERANCES)
        print(line)
    print(row('dqlqr plan(solver="euler")', med(times["euler"]) * 1e3, "ms", width=44))
    print(f"{'error of euler vs the reference':44s}{errors(*out['euler'], ref):>28s}")
    tight = f"plain {TOLERANCES[-1][0]:g}"
    for rtol, atol in TOLERANCES:
        what = f"lsoda plan vs plain LSODA at rtol {rtol:g}, atol {atol:g}"
        print(verdict(ratio(f"lsoda {rtol:g}", f"plain {rtol:g}"), 0.5, what))
    print(verdict(ratio("euler", tight), 1.0, f"euler plan vs plain LSODA at rtol {tight[6:]}"))


if __name__ == "__main__":
    main()
