"""The planner: error dynamics, the three Riccati solvers against ground truth, schedule files."""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from dqlqr import dualquat as dq
from dqlqr.errors import InputError, RunError, ScheduleError, TrajectoryError
from dqlqr.grid import CHUNK
from dqlqr.planner import (
    SOLVERS,
    Schedule,
    error_dynamics,
    plan,
    plan_many,
    riccati_rhs,
    weights_hash,
)
from dqlqr.planner.schedule import weights_hashes
from dqlqr.trajectory import (
    ConstantTrajectory,
    FunctionTrajectory,
    PaperTrajectory,
    SampledTrajectory,
    Trajectory,
)
from dqlqr.weights import Weights
from riccati_reference import full_solve

PAPER = PaperTrajectory()


@pytest.fixture(scope="module")
def paper_plans() -> dict[str, Schedule]:
    """The paper's plan (r = 0.001, 3 s, 1 ms) by each solver, computed once."""
    return {s: plan(PAPER, Weights.paper(r=0.001), 3.0, 0.001, solver=s) for s in SOLVERS}


class Screw(Trajectory):
    """``h_d(t) = h0 exp(t g)`` for a constant pure ``g``, so ``h_d* dh_d = g``: ``A`` is constant.

    The exponential is computed independently of dqlqr: ``vec exp(t g) = expm(t H8+(g)) vec 1``.
    """

    def __init__(self, h0: np.ndarray, g: np.ndarray) -> None:
        self.h0, self.g = h0, g

    def sample(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        e = scipy.linalg.expm(t[..., None, None] * dq.hplus(self.g)) @ dq.ONE
        h = dq.mul(self.h0, e)
        return h, dq.mul(h, self.g)

    def describe(self) -> dict[str, Any]:
        return {"kind": "screw", "g": self.g.tolist()}


G = 0.5 * np.array([0.0, 0.3, -0.2, 0.5, 0.0, 0.1, 0.4, -0.3])
SCREW = Screw(PAPER.sample(0.0)[0], G)


class ConstantDrift:
    """A modelled disturbance with constant terms (the protocol of ``plan(disturbance=...)``)."""

    def __init__(self, da: np.ndarray, dc: np.ndarray) -> None:
        self.da, self.dc = da, dc

    def error_terms(self, t: np.ndarray, h_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = np.shape(t)
        return np.broadcast_to(self.da, n + (8, 8)), np.broadcast_to(self.dc, n + (8,))

    def describe(self) -> dict[str, Any]:
        return {"kind": "constant_drift"}


# ----------------------------------------------------------------------- error dynamics


def test_error_dynamics_of_a_screw_is_constant() -> None:
    h, dh = SCREW.sample(np.linspace(0, 2, 5))
    np.testing.assert_allclose(dq.norm(h), np.tile([1.0, 0.0], (5, 1)), atol=1e-14)
    A, c = error_dynamics(h, dh)
    np.testing.assert_allclose(A, np.broadcast_to(dq.hminus(G), (5, 8, 8)), atol=1e-14)
    np.testing.assert_allclose(c, np.broadcast_to(-G, (5, 8)), atol=1e-14)


def test_error_dynamics_match_a_finite_difference_of_the_error() -> None:
    # Eq. (5) with u = 0 (the pose h held still): de/dt = A e + c, e = 1 - h* h_d(t)
    h = dq.normalize(np.array([0.1, 0.9, 0.3, -0.2, 0.05, -0.4, 0.2, 0.3]))
    t = np.linspace(0, 3, 31)
    e = dq.error(h, PAPER.sample(t)[0])
    de = (dq.error(h, PAPER.sample(t + 1e-6)[0]) - dq.error(h, PAPER.sample(t - 1e-6)[0])) / 2e-6
    A, c = error_dynamics(*PAPER.sample(t))
    np.testing.assert_allclose((A @ e[..., None])[..., 0] + c, de, atol=1e-8)


def test_error_dynamics_adds_disturbance_terms() -> None:
    h, dh = PAPER.sample([0.1, 0.2])
    A0, c0 = error_dynamics(h, dh)
    A, c = error_dynamics(h, dh, (np.eye(8), np.ones(8)))
    np.testing.assert_array_equal(A, A0 + np.eye(8))
    np.testing.assert_array_equal(c, c0 + 1.0)
    with pytest.raises(InputError, match="disturbance_terms"):
        error_dynamics(h, dh, (np.eye(3), np.ones(8)))


# ------------------------------------------------------------------- solver ground truth


@pytest.mark.parametrize(("solver", "step"), [("euler", 0.005), ("rk4", 0.01), ("lsoda", 0.01)])
def test_long_horizon_tends_to_the_algebraic_riccati_solution(solver: str, step: float) -> None:
    A = dq.hminus(G)
    c = -G
    q, r = np.diag(np.linspace(0.5, 2.0, 8)), 0.25
    # scipy solves A^T X + X A - X B R^-1 B^T X + Q = 0: with B = I that is our Pdot = 0
    X = scipy.linalg.solve_continuous_are(A, np.eye(8), q, r * np.eye(8))
    dP, _ = riccati_rhs(X, np.zeros(8), A, c, q, np.eye(8) / r)
    assert np.abs(dP).max() < 1e-12
    # the feed-forward tends to its fixed point: (P R^-1 - A^T) xi = P c
    xi_inf = np.linalg.solve(X / r - A.T, X @ c)
    w = Weights(s=0.0, q=q, r=r)
    errors = []
    for horizon in (1.0, 2.0, 16.0):
        sch = plan(SCREW, w, horizon, step, solver=solver)
        errors.append(np.abs(sch.P[0] - X).max() / np.abs(X).max())
    # the slowest closed-loop mode of A - R^-1 X decays at 1.69 /s, so the gap in P closes like
    # exp(-2 * 1.69 T) and in xi like exp(-1.69 T) (2e-12 at T = 16); what is left is the
    # solver's own error (none for euler, whose fixed point is exactly the CARE)
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-9
    np.testing.assert_allclose(sch.xi[0], xi_inf, atol=1e-9 * np.abs(xi_inf).max())


def test_rk4_and_lsoda_agree_on_the_paper_plan(paper_plans: dict[str, Schedule]) -> None:
    # Both are accurate far beyond the step: rk4's own error is O(step^4) ~ 5e-10 here
    # (measured by halving the step), lsoda runs at rtol 1e-10. max |P| = 0.0316.
    rk4, lsoda = paper_plans["rk4"], paper_plans["lsoda"]
    scale = np.abs(rk4.P).max()
    assert np.abs(rk4.P - lsoda.P).max() < 5e-8 * scale
    assert np.abs(rk4.xi - lsoda.xi).max() < 5e-8 * np.abs(rk4.xi).max()


def test_euler_is_first_order(paper_plans: dict[str, Schedule]) -> None:
    # euler's global error is O(step): at 1 ms it is about 0.6% of max |P| (1.9e-4), and it
    # doubles when the step doubles
    rk4 = paper_plans["rk4"]
    scale = np.abs(rk4.P).max()
    gap_1ms = np.abs(paper_plans["euler"].P - rk4.P).max()
    assert gap_1ms < 0.01 * scale
    assert np.abs(paper_plans["euler"].xi - rk4.xi).max() < 0.01 * np.abs(rk4.xi).max()
    w = Weights.paper(r=0.001)
    gap_2ms = np.abs(plan(PAPER, w, 3.0, 0.002).P - plan(PAPER, w, 3.0, 0.002, "rk4").P).max()
    assert 1.8 < gap_2ms / gap_1ms < 2.2


def test_lsoda_restarts_at_knots_off_the_grid() -> None:
    # the kinks of Q and R at 0.2505, 0.5005 and 0.7505 s are between the 1 ms grid points but
    # on the 0.5 ms grid, where rk4 integrates each smooth piece to O(step^4)
    w = Weights(s=0.0, q=[[0.2505, 0.001], [0.7505, 1.0]], r=[[0.0, 0.01], [0.5005, 0.02]])
    fine = plan(PAPER, w, 1.0, 0.0005, solver="rk4")
    lsoda = plan(PAPER, w, 1.0, 0.001, solver="lsoda")
    assert np.abs(fine.P[::2] - lsoda.P).max() < 1e-8 * np.abs(lsoda.P).max()
    assert np.abs(fine.xi[::2] - lsoda.xi).max() < 1e-8 * np.abs(lsoda.xi).max()


def test_plan_terminal_conditions_and_symmetry(paper_plans: dict[str, Schedule]) -> None:
    for sch in paper_plans.values():
        np.testing.assert_array_equal(sch.P[-1], np.zeros((8, 8)))
        np.testing.assert_array_equal(sch.xi[-1], np.zeros(8))
        np.testing.assert_array_equal(sch.P, np.swapaxes(sch.P, 1, 2))
        assert np.linalg.eigvalsh(sch.P[0])[0] > 0
    s = np.diag(np.arange(8.0))
    sch = plan(PAPER, Weights(s=s, q=1.0, r=0.1), 0.1, 0.01, solver="rk4")
    np.testing.assert_array_equal(sch.P[-1], s)


@pytest.mark.parametrize("solver", SOLVERS)
def test_xi_stays_zero_when_c_is_zero(solver: str) -> None:
    # c = 0 (a held pose) and a modelled disturbance giving A != 0 but dc = 0
    hold = ConstantTrajectory(PAPER.sample(0.0)[0])
    drift = ConstantDrift(dq.hminus(G), np.zeros(8))
    sch = plan(hold, Weights.paper(r=0.01), 1.0, 0.01, solver=solver, disturbance=drift)
    assert np.all(sch.xi == 0.0)
    assert np.abs(sch.P[0]).max() > 0.01
    assert sch.meta["disturbance"] == {"kind": "constant_drift"}


def test_disturbance_enters_the_plan_as_c_plus_dc() -> None:
    # planning the held pose with dc equals planning the screw (same A, c) without it
    hold = ConstantTrajectory(SCREW.sample(0.0)[0])
    w = Weights(q=1.0, r=0.1)
    a = plan(hold, w, 1.0, 0.01, "rk4", disturbance=ConstantDrift(dq.hminus(G), -G))
    b = plan(SCREW, w, 1.0, 0.01, "rk4")
    np.testing.assert_allclose(a.P, b.P, atol=1e-13)
    np.testing.assert_allclose(a.xi, b.xi, atol=1e-13)


def test_euler_refuses_tiny_r_and_lsoda_does_not() -> None:
    # explicit euler needs step * 2 sqrt(q / r) < 2: at r = 1e-7 that is 6.3 > 2
    w = Weights.paper(r=1e-7)
    with pytest.raises(InputError, match=r"too large for solver 'euler'.*\"lsoda\".*0\.0002 s"):
        plan(PAPER, w, 3.0, 0.001)
    sch = plan(PAPER, w, 3.0, 0.001, solver="lsoda")
    # P tends to sqrt(q r) I = 3.2e-4 I where q = 1
    np.testing.assert_allclose(np.diag(sch.P[1500]), np.sqrt(1e-7), rtol=0.05)


# ------------------------------------------------------- lsoda against independent solves

TIGHT_HORIZON, TIGHT_STEP = 1.5, 0.01  # past the q ramp (0.5 to 1 s), on a 10 ms grid


@pytest.fixture(scope="module")
def tight_paper_solve() -> tuple[np.ndarray, np.ndarray]:
    """The paper's plan (r = 0.001) over 1.5 s on the 10 ms grid, at rtol 1e-13, atol 1e-16."""
    return full_solve(Weights.paper(r=0.001), TIGHT_HORIZON, TIGHT_STEP, 1e-13, 1e-16)


@pytest.mark.parametrize(("rtol", "atol"), [(1e-8, 1e-10), (1e-10, 1e-12)])
def test_lsoda_is_as_accurate_as_the_plain_solve_at_the_same_tolerances(
    tight_paper_solve: tuple[np.ndarray, np.ndarray], rtol: float, atol: float
) -> None:
    P_ref, xi_ref = tight_paper_solve
    w = Weights.paper(r=0.001)
    ours = plan(PAPER, w, TIGHT_HORIZON, TIGHT_STEP, solver="lsoda", rtol=rtol, atol=atol)
    P_plain, xi_plain = full_solve(w, TIGHT_HORIZON, TIGHT_STEP, rtol, atol)
    for got, plain, ref in ((ours.P, P_plain, P_ref), (ours.xi, xi_plain, xi_ref)):
        err = np.abs(got - ref).max()
        # the global error is a few local tolerances (measured: 0.3 to 2 of them)...
        assert err <= 5 * (rtol * np.abs(ref).max() + atol)
        # ... and the plain solve's, to within how the step sequences differ (measured 1.00 to
        # 1.06: the same LSODA, on 44 unknowns instead of 72, with the interpolated A, c)
        assert err <= 1.2 * np.abs(plain - ref).max()


def test_lsoda_refines_the_interpolation_of_a_c_on_a_coarse_grid(
    tight_paper_solve: tuple[np.ndarray, np.ndarray],
) -> None:
    # a 50 ms grid: A and c sampled only at the half step (25 ms) would be off by about 1e-5
    # of their size (the spline's error ~ (5/384) (omega h)^4); refined, the plan is as
    # accurate as on a fine grid
    P_ref, xi_ref = (a[::5] for a in tight_paper_solve)
    sch = plan(PAPER, Weights.paper(r=0.001), TIGHT_HORIZON, 0.05, solver="lsoda")
    assert np.abs(sch.P - P_ref).max() <= 5 * (1e-10 * np.abs(P_ref).max() + 1e-12)
    assert np.abs(sch.xi - xi_ref).max() <= 5 * (1e-10 * np.abs(xi_ref).max() + 1e-12)


def test_lsoda_follows_a_sampled_reference_as_closely_as_the_plain_solve() -> None:
    # a spline through 10 ms samples is only piecewise smooth: its A, c are interpolated more
    # finely than twice per step (measured at rtol 1e-10: P 1.3x, xi 1.9x the plain solve's
    # error; with two samples per step as before, 5x and 28x)
    ts = np.arange(61) * 0.01
    h = PAPER.sample(ts)[0]
    position = 2 * dq.qmul(h[:, 4:], dq.qconj(h[:, :4]))[:, 1:]
    sampled = SampledTrajectory(ts, position, h[:, :4])
    w = Weights.paper(r=0.001)
    P_ref, xi_ref = full_solve(w, 0.6, 0.01, 1e-12, 1e-15, sampled)
    for rtol, atol in ((1e-8, 1e-10), (1e-10, 1e-12)):
        ours = plan(sampled, w, 0.6, 0.01, solver="lsoda", rtol=rtol, atol=atol)
        P_plain, xi_plain = full_solve(w, 0.6, 0.01, rtol, atol, sampled)
        for got, plain, ref in ((ours.P, P_plain, P_ref), (ours.xi, xi_plain, xi_ref)):
            assert np.abs(got - ref).max() <= 2.5 * np.abs(plain - ref).max()


def test_lsoda_jacobian_is_the_derivative_of_its_right_hand_side() -> None:
    # LSODA's stiff phase uses the analytic Jacobian: central differences of the right-hand
    # side, on a segment where Q and R both vary
    from dqlqr.planner import solvers

    w = Weights(s=0.0, q=[[0.0, 0.5], [1.0, 2.0]], r=[[0.0, 0.01], [1.0, 0.03]])
    t = np.arange(101) * 0.01
    dynamics = solvers.AugmentedDynamics(PAPER, None, t, *PAPER.sample(t), 1e-10)
    rhs, jac = solvers.segment_equations(dynamics, w, 1.0, 0.0)
    y = np.random.default_rng(3).normal(size=44)
    J = jac(0.37, y)
    h = 1e-6
    fd = np.stack([(rhs(0.37, y + h * e) - rhs(0.37, y - h * e)) / (2 * h) for e in np.eye(44)], 1)
    assert J.shape == (44, 44)
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * np.abs(J).max())
    # and the right-hand side is Eq. (13) (riccati_rhs) on the packed unknowns
    P = np.zeros((8, 8))
    P[np.triu_indices(8)] = y[:36]
    P = P + np.triu(P, 1).T
    A, c = error_dynamics(*PAPER.sample(0.37))
    dP, dxi = riccati_rhs(P, y[36:], A, c, w.q.at(0.37), np.linalg.inv(w.r.at(0.37)))
    np.testing.assert_allclose(
        rhs(0.37, y),
        np.concatenate([dP[np.triu_indices(8)], dxi]),
        rtol=1e-9,
        atol=1e-9 * np.abs(dP).max(),
    )


def test_plan_many_lsoda_equals_plan_one_by_one() -> None:
    ws = [Weights.paper(r=r) for r in (0.1, 0.05, 0.001)]
    many = plan_many(PAPER, ws, 1.0, 0.01, solver="lsoda", rtol=1e-9, atol=1e-11)
    for w, sch in zip(ws, many, strict=True):
        one = plan(PAPER, w, 1.0, 0.01, solver="lsoda", rtol=1e-9, atol=1e-11)
        np.testing.assert_array_equal(sch.P, one.P)
        np.testing.assert_array_equal(sch.xi, one.xi)
        assert sch.meta == one.meta


def test_lsoda_disturbance_enters_as_c_plus_dc() -> None:
    # the held pose with a drift giving A = H8-(G), c = -G is the screw, planned without one
    hold = ConstantTrajectory(SCREW.sample(0.0)[0])
    w = Weights(q=1.0, r=0.1)
    a = plan(hold, w, 1.0, 0.01, "lsoda", disturbance=ConstantDrift(dq.hminus(G), -G))
    b = plan(SCREW, w, 1.0, 0.01, "lsoda")
    np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-10 * np.abs(b.P).max())
    np.testing.assert_allclose(a.xi, b.xi, rtol=0, atol=1e-10 * np.abs(b.xi).max())


@pytest.mark.parametrize(
    ("rtol", "atol", "pattern"),
    [
        (0.0, 1e-12, "rtol: expected a finite tolerance > 0 for solver 'lsoda', got 0.0"),
        (-1e-8, 1e-12, "rtol: expected a finite tolerance > 0"),
        (np.nan, 1e-12, "rtol: expected a finite tolerance > 0"),
        ("tight", 1e-12, "rtol: expected a finite tolerance > 0 for solver 'lsoda', got 'tight'"),
        (1e-8, np.inf, "atol: expected a finite tolerance > 0"),
        (1e-8, 0.0, "atol: expected a finite tolerance > 0"),
    ],
)
def test_lsoda_refuses_bad_tolerances(rtol: Any, atol: Any, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        plan(PAPER, Weights.paper(), 1.0, 0.01, solver="lsoda", rtol=rtol, atol=atol)
    with pytest.raises(InputError, match=pattern):
        plan_many(PAPER, [Weights.paper()], 1.0, 0.01, solver="lsoda", rtol=rtol, atol=atol)


def test_lsoda_failure_is_a_run_error_naming_the_segment() -> None:
    with pytest.raises(RunError, match=r"solver 'lsoda' failed between t = 0 and 0\.1 s: .+; try"):
        plan(PAPER, Weights.paper(), 0.1, 0.01, solver="lsoda", rtol=1e-300, atol=1e-300)


# ------------------------------------------------------------------------------ inputs


@pytest.mark.parametrize(
    ("horizon", "step", "pattern"),
    [
        (3.0, 0.0, "step: expected a finite time > 0"),
        (3.0, -0.001, "step: expected a finite time > 0"),
        (3.0, np.nan, "step: expected a finite time > 0"),
        (3.0, np.inf, "step: expected a finite time > 0"),
        (3.0, 0.0007, r"does not divide the horizon 3 s"),
        (1.0, 3.0, r"does not divide the horizon"),
        (0.0, 0.001, "horizon: expected a finite time > 0"),
        (-3.0, 0.001, "horizon: expected a finite time > 0"),
        (np.inf, 0.001, "horizon: expected a finite time > 0"),
        ("x", 0.001, "expected numbers"),
    ],
)
def test_bad_grid_is_refused(horizon: Any, step: Any, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        plan(PAPER, Weights.paper(), horizon, step)


def test_grid_within_rounding_is_accepted() -> None:
    sch = plan(PAPER, Weights.paper(), 0.3, 0.1)  # 0.3 / 0.1 = 2.9999999999999996
    assert sch.n_steps == 3
    np.testing.assert_array_equal(sch.t, [0.0, 0.1, 0.2, 0.1 * 3])


def test_unknown_solver_lists_the_valid_ones() -> None:
    with pytest.raises(InputError, match="solver: expected one of euler, rk4, lsoda, got 'bdf'"):
        plan(PAPER, Weights.paper(), 1.0, 0.01, solver="bdf")


def test_trajectory_must_cover_the_horizon() -> None:
    short = FunctionTrajectory(lambda t: PAPER.sample(t)[0], lambda t: PAPER.sample(t)[1], "s", 1)
    with pytest.raises(TrajectoryError, match="shorter than the horizon"):
        plan(short, Weights.paper(), 2.0, 0.01)


# ---------------------------------------------------------------------------- schedule


def test_schedule_properties_and_meta(paper_plans: dict[str, Schedule]) -> None:
    sch = paper_plans["euler"]
    assert (sch.step, sch.horizon, sch.n_steps) == (0.001, 3.0, 3000)
    assert sch.t.shape == (3001,) and sch.P.shape == (3001, 8, 8) and sch.xi.shape == (3001, 8)
    np.testing.assert_array_equal(sch.Rinv, np.broadcast_to(1000 * np.eye(8), (3001, 8, 8)))
    m = sch.meta
    assert json.loads(json.dumps(m)) == m
    assert m["format_version"] == 1
    assert m["solver"] == "euler" and m["step"] == 0.001 and m["horizon"] == 3.0
    assert m["trajectory"] == PAPER.describe()
    assert m["weights"] == Weights.paper().describe()
    assert len(m["reference_hash"]) == 64 and len(m["weights_hash"]) == 64
    assert m["disturbance"] is None and m["disturbance_hash"] is None
    assert paper_plans["lsoda"].meta["solver_options"] == {"rtol": 1e-10, "atol": 1e-12}
    assert sch.index(1.5) == 1500 and sch.index(3.0) == 3000
    with pytest.raises(InputError, match="outside"):
        sch.index(3.1)
    with pytest.raises(ValueError, match="read-only"):
        sch.P[0, 0, 0] = 1.0


def test_command_is_minus_rinv_p_e_plus_xi(paper_plans: dict[str, Schedule]) -> None:
    sch = paper_plans["rk4"]
    rng = np.random.default_rng(0)
    e = rng.normal(size=(sch.t.size, 8))
    want = -np.einsum("kij,kj->ki", sch.Rinv, np.einsum("kij,kj->ki", sch.P, e) + sch.xi)
    got = np.stack([sch.command(k, e[k]) for k in range(0, sch.t.size, 100)])
    np.testing.assert_allclose(got, want[::100], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(sch.commands(e), want, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(sch.commands(e[5:8], [5, 6, 7]), want[5:8], rtol=1e-13, atol=1e-15)


def test_save_load_round_trip_is_bit_identical(
    paper_plans: dict[str, Schedule], tmp_path: Path
) -> None:
    sch = paper_plans["lsoda"]
    path = sch.save(tmp_path / "s.npz")
    back = Schedule.load(path)
    for name in ("t", "P", "xi", "Rinv"):
        assert getattr(back, name).tobytes() == getattr(sch, name).tobytes()
    assert back.meta == sch.meta
    assert os.listdir(tmp_path) == ["s.npz"]  # no temporary file left behind
    back.check_matches(PAPER, Weights.paper(r=0.001), 0.001, 3.0)
    sch.save(path)  # overwriting is fine
    assert Schedule.load(path).meta == sch.meta


def test_save_refuses_a_missing_folder(tmp_path: Path) -> None:
    sch = plan(PAPER, Weights.paper(), 0.1, 0.01)
    with pytest.raises(InputError, match=r"nowhere.*does not exist"):
        sch.save(tmp_path / "nowhere" / "s.npz")


def test_check_matches_names_the_difference(paper_plans: dict[str, Schedule]) -> None:
    sch = paper_plans["euler"]
    w = Weights.paper(r=0.001)
    sch.check_matches(PAPER, w, 0.001, 3.0)
    moved = PaperTrajectory(center=(0.99707, 0.1, 1.08))
    cases = [
        ((PAPER, w, 0.002, 3.0), "step differs: the schedule has 0.001 s, asked for 0.002 s"),
        ((PAPER, w, 0.001, 2.0), "horizon differs"),
        ((moved, w, 0.001, 3.0), "reference differs"),
        ((PAPER, Weights.paper(r=0.1), 0.001, 3.0), "weights differ"),
    ]
    for args, pattern in cases:
        with pytest.raises(ScheduleError, match=pattern):
            sch.check_matches(*args)
    drift = ConstantDrift(np.zeros((8, 8)), np.ones(8))
    with pytest.raises(ScheduleError, match="disturbance differs"):
        sch.check_matches(PAPER, w, 0.001, 3.0, disturbance=drift)


@pytest.fixture
def small(tmp_path: Path) -> tuple[Schedule, Path]:
    sch = plan(PAPER, Weights.paper(), 0.5, 0.01)
    return sch, sch.save(tmp_path / "small.npz")


def _rewrite(path: Path, **changes: Any) -> None:
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    for k in [k for k, v in changes.items() if v is None]:
        del arrays[k]
    np.savez(path, **arrays)


def test_load_refuses_missing_and_non_npz_files(small: tuple[Schedule, Path]) -> None:
    _, path = small
    with pytest.raises(ScheduleError, match=r"schedule file '.*nope.npz' does not exist"):
        Schedule.load(path.parent / "nope.npz")
    with pytest.raises(ScheduleError, match="is not a file"):
        Schedule.load(path.parent)
    text = path.parent / "text.npz"
    text.write_text("hello")
    with pytest.raises(ScheduleError, match=r"'.*text.npz' is not a valid .npz schedule"):
        Schedule.load(text)
    npy = path.parent / "one.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(ScheduleError, match=r"a single \.npy array, not an \.npz schedule"):
        Schedule.load(npy)


def test_load_refuses_truncated_and_corrupted_files(small: tuple[Schedule, Path]) -> None:
    _, path = small
    data = path.read_bytes()
    truncated = path.parent / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ScheduleError, match=r"truncated.npz' is not a valid .npz schedule"):
        Schedule.load(truncated)
    # flip bytes inside P's data: the zip CRC catches it
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("P.npy")
    offset = info.header_offset + 30 + len(info.filename) + 200
    corrupted = path.parent / "corrupted.npz"
    corrupted.write_bytes(
        data[:offset] + bytes(b ^ 0xFF for b in data[offset : offset + 8]) + data[offset + 8 :]
    )
    with pytest.raises(ScheduleError, match=r"corrupted.npz' is not a valid .npz schedule"):
        Schedule.load(corrupted)


def test_load_refuses_bad_contents(small: tuple[Schedule, Path]) -> None:
    sch, path = small
    nan_p = sch.P.copy()
    nan_p[3, 1, 2] = nan_p[3, 2, 1] = np.nan
    asym = sch.P.copy()
    asym[10, 0, 1] += 1e-3
    meta = dict(sch.meta)
    cases: list[tuple[dict[str, Any], str]] = [
        ({"P": nan_p}, r"'P' has NaN or inf \(first at index 3\)"),
        ({"P": asym}, r"'P' is not symmetric at t = 0.1 s"),
        ({"xi": sch.xi[:-1]}, r"'xi' must have shape \(51, 8\)"),
        ({"Rinv": None}, r"lacks the arrays \['Rinv'\]"),
        ({"t": sch.t * 1.5}, r"meta step = 0.01 but the grid has 0.015"),
        ({"t": sch.t[::-1].copy()}, "'t' must start at 0"),
        ({"meta": np.array("{not json")}, "'meta' is not valid JSON"),
        ({"meta": np.array(json.dumps({**meta, "format_version": 2}))}, "format_version is 2"),
        ({"meta": np.array(json.dumps({"format_version": 1}))}, "'meta' lacks the key 'step'"),
    ]
    for change, pattern in cases:
        bad = path.parent / "bad.npz"
        bad.write_bytes(path.read_bytes())
        _rewrite(bad, **change)
        with pytest.raises(ScheduleError, match=pattern) as info:
            Schedule.load(bad)
        assert "bad.npz" in str(info.value)


def test_loaded_schedule_with_another_hash_is_refused(small: tuple[Schedule, Path]) -> None:
    sch, path = small
    _rewrite(path, meta=np.array(json.dumps({**sch.meta, "reference_hash": "0" * 64})))
    with pytest.raises(ScheduleError, match="reference differs"):
        Schedule.load(path).check_matches(PAPER, Weights.paper(), 0.01, 0.5)


# ------------------------------------------------------------------- speed and memory (#6)


def _plain_euler(
    trajectory: Trajectory, weights: Weights, horizon: float, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (13) by the paper's finite difference, as it reads: the reference for ``plan``."""
    n = round(horizon / step)
    t = np.arange(n + 1) * step
    A, c = error_dynamics(*trajectory.sample(t))
    Q, Rinv = weights.q.at(t), np.linalg.inv(weights.r.at(t))
    P, xi = np.empty((n + 1, 8, 8)), np.empty((n + 1, 8))
    P[n], xi[n] = weights.S, 0.0
    for k in range(n, 0, -1):
        p, x, a = P[k], xi[k], A[k]
        P[k - 1] = p + step * (p @ a + a.T @ p - p @ Rinv[k] @ p + Q[k])
        xi[k - 1] = x + step * (a.T @ x - p @ Rinv[k] @ x + p @ c[k])
    return P, xi


def test_euler_plan_equals_the_plain_recursion_across_chunks() -> None:
    """The chunked, batched 9x9 recursion is Eq. (13) by euler; 5000 steps span two chunks."""
    weights = Weights(s=0.2, q=[[0.0, 0.01], [3.0, 2.0]], r=[[0.0, 0.05], [5.0, 0.02]])
    P, xi = _plain_euler(PAPER, weights, 5.0, 0.001)
    sch = plan(PAPER, weights, 5.0, 0.001)
    assert sch.n_steps > CHUNK
    np.testing.assert_allclose(sch.P, P, rtol=0, atol=1e-12 * np.abs(P).max())
    np.testing.assert_allclose(sch.xi, xi, rtol=0, atol=1e-12 * np.abs(xi).max())
    us = sch.commands(np.ones((sch.t.size, 8)))
    got = np.stack([sch.command(k, np.ones(8)) for k in range(sch.t.size)])
    np.testing.assert_allclose(got, us, rtol=1e-13, atol=1e-15)


def test_plan_many_equals_plan_one_by_one() -> None:
    ws = [Weights.paper(r=r) for r in (0.1, 0.05, 0.001)]
    for solver in ("euler", "rk4"):
        many = plan_many(PAPER, ws, 1.0, 0.001, solver=solver)
        for w, sch in zip(ws, many, strict=True):
            one = plan(PAPER, w, 1.0, 0.001, solver=solver)
            np.testing.assert_allclose(sch.P, one.P, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(sch.xi, one.xi, rtol=1e-13, atol=1e-15)
            assert sch.meta == one.meta


#: R of each kind the euler recursion treats: a scalar, a diagonal, a full and a varying one
KINDS_OF_R = (
    0.003,
    list(np.linspace(0.01, 0.08, 8)),
    (np.full((8, 8), 0.001) + 0.01 * np.eye(8)).tolist(),
    [[0.0, 0.05], [2.0, 0.02]],
)


def test_plan_many_euler_is_the_plain_recursion_for_every_kind_of_weight() -> None:
    """One batch of every kind of R, with two different Q: each schedule is Eq. (13) by euler
    as it reads."""
    ws = [Weights(s=0.2, q=[[0.0, 0.01], [1.0, 2.0]], r=r) for r in KINDS_OF_R]
    ws.append(Weights(s=list(np.linspace(0.1, 0.8, 8)), q=list(np.linspace(0.5, 2.0, 8))))
    for w, sch in zip(ws, plan_many(PAPER, ws, 2.0, 0.001), strict=True):
        P, xi = _plain_euler(PAPER, w, 2.0, 0.001)
        np.testing.assert_allclose(sch.P, P, rtol=0, atol=1e-12 * np.abs(P).max())
        np.testing.assert_allclose(sch.xi, xi, rtol=0, atol=1e-12 * np.abs(xi).max())


def test_a_schedule_has_the_same_bits_whatever_weights_share_its_plan_many() -> None:
    """A run of a sweep must not depend on its batch mates: planned alone, among diagonal
    R (rows scaled), among full and varying R (products), a schedule is the same bit for bit."""
    ws = [Weights.paper(r=r) for r in KINDS_OF_R]
    for w in ws:
        alone = plan(PAPER, w, 1.0, 0.001)
        for mates in ([Weights.paper(r=0.1)], ws, [Weights(q=2.0, r=0.02)] + ws[::-1]):
            batch = [*mates, w]
            sch = plan_many(PAPER, batch, 1.0, 0.001)[-1]
            assert np.array_equal(sch.P_upper, alone.P_upper)
            assert np.array_equal(sch.xi, alone.xi)
            assert sch.meta == alone.meta


def test_weights_hash_is_the_sha256_of_the_rounded_samples() -> None:
    """The shortcuts (a shared S and Q, a constant weight's repeated bytes) change no digest:
    the hash is that of ``S``, ``Q(t_k)``, ``R(t_k)`` rounded to 12 decimals, over two chunks."""
    t = np.arange(CHUNK + 905) * 0.001
    ws = [Weights.paper(r=r) for r in KINDS_OF_R] + [Weights(s=0.1, q=2.0, r=1.0 / 3.0)]
    for w, got in zip(ws, weights_hashes(ws, t), strict=True):
        h = hashlib.sha256()
        for a in (w.S, w.q.at(t), w.r.at(t)):
            h.update((np.round(a, 12) + 0.0).astype("<f8").tobytes())
        assert got == h.hexdigest() == weights_hash(w, t)


def test_schedule_stores_the_upper_triangle_and_a_constant_rinv_once() -> None:
    sch = plan(PAPER, Weights.paper(), 1.0, 0.001)
    assert sch.P_upper.shape == (1001, 36)
    np.testing.assert_array_equal(
        sch.P[:, np.triu_indices(8)[0], np.triu_indices(8)[1]], sch.P_upper
    )
    np.testing.assert_array_equal(sch.P, np.swapaxes(sch.P, 1, 2))
    assert sch.Rinv.base is not None and sch.Rinv.strides[0] == 0  # a view of one matrix
    np.testing.assert_allclose(sch.gain, sch.Rinv @ sch.P, rtol=0, atol=0)


def test_plan_many_refuses_a_step_too_large_for_any_of_the_weights() -> None:
    with pytest.raises(InputError, match="too large for solver 'euler'"):
        plan_many(PAPER, [Weights.paper(r=0.1), Weights.paper(r=1e-7)], 3.0, 0.001)
