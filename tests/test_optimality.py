"""The cost J of a run, the Crocoddyl problem of the same cost, and `dqlqr optimality`.

Ground truths: the cost written out step by step from the paper's formulas; Crocoddyl's own
finite differences (``ActionModelNumDiff``) for the action model's derivatives; the problem's
cost on the run's rollout; a reference held at the start pose (``J_opt = 0``); the figure of
issue 16 (a 0.08% gap for the paper's LQR run).
"""

from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.cost import TrackingCost
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import InputError, MissingExtra
from dqlqr.trajectory import ConstantTrajectory
from dqlqr.weights import Weights

#: The issue's figure: warm-started from the paper's LQR r = 0.001 run, FDDP converged to a cost
#: 0.08% below the run's. Ours must be within GAP_TOL of it (absolute, in fractions).
ISSUE_GAP = 0.0008
GAP_TOL = 0.00005


@pytest.fixture(scope="module")
def paper():
    return dqlqr.load_scenario("paper")


def coarse(scn, **kw):
    """The scenario on a 10 ms grid (300 steps over 3 s): the same problem, ten times faster."""
    return scn.with_overrides(step=0.01, **kw)


def written_out_cost(trace, weights, robot, h_base=None):
    """J step by step, from the formulas: e_k = 1 - h_k* h_d,k, N_k = H8-(h_d,k) C8 J_k,
    u_k = -N_k qdot_k, J = tau sum (e'Qe + u'Ru) + e_N' S e_N."""
    tau = trace.t[1] - trace.t[0]
    total = 0.0
    n = trace.t.size - 1
    for k in range(n + 1):
        h, J = robot.pose_and_jacobian(trace.q[k])
        if h_base is not None:
            h, J = dq.mul(h_base[k], h), dq.hplus(h_base[k]) @ J
        if h @ trace.h[k] < 0:
            h, J = -h, -J
        e = dq.error(h, trace.h_d[k])
        if k == n:
            total += e @ weights.S @ e
            break
        N = dq.hminus(trace.h_d[k]) @ dq.C8 @ J
        u = -N @ trace.qdot[k]
        Q, R = weights.q.at(trace.t[k]), weights.r.at(trace.t[k])
        total += tau * (e @ Q @ e + u @ R @ u)
    return float(total)


# --------------------------------------------------------------------------- the cost J


@pytest.mark.parametrize("controller", ["lqr", "k", "kff"])
def test_cost_is_the_formula_written_out(paper, controller):
    scn = coarse(paper, controller=controller)
    trace = scn.simulate()
    J = dqlqr.cost(trace, scn.weights, scn.robot)
    assert J == pytest.approx(written_out_cost(trace, scn.weights, scn.robot), rel=1e-12)
    assert trace.meta["cost"] == J
    # u = -N qdot is what the arm realised, not the controller's command: the two differ
    tc = TrackingCost.from_trace(trace, scn.weights, scn.robot)
    assert tc.total(trace.e, trace.u) != pytest.approx(J, rel=1e-3)


def test_cost_with_a_drifting_base_and_a_terminal_weight(paper):
    weights = Weights(s=2.0, q=[[0.0, 0.01], [0.1, 1.0]], r=[0.002] * 4 + [0.001] * 4)
    drift = BaseDrift(linear=[0.04, -0.03, 0.0], angular=[0.0, 0.0, 0.2])
    scn = dataclasses.replace(
        coarse(paper, controller="kff", horizon=0.5), weights=weights, disturbance=drift
    )
    trace = scn.simulate()
    J = dqlqr.cost(trace, weights, scn.robot, drift)
    expected = written_out_cost(trace, weights, scn.robot, drift.pose(trace.t))
    assert J == pytest.approx(expected, rel=1e-12)
    assert trace.meta["cost"] == pytest.approx(J, rel=1e-15)
    # the loop records u = -N qdot (u_arm); recomputed from the kinematics, it needs the drift:
    # with it the two agree, without it N (and so u) is wrong and the cost is off
    assert trace.u_arm is not None
    bare = dataclasses.replace(trace, u_arm=None)
    assert dqlqr.cost(bare, weights, scn.robot, drift) == pytest.approx(J, rel=1e-12)
    assert dqlqr.cost(bare, weights, scn.robot) != pytest.approx(J, rel=1e-5)


def test_cost_with_full_and_varying_weights_is_the_formula_written_out(paper):
    """Weights that are neither constant nor diagonal (a full R, a Q ramping to a full
    matrix): the cost's quadratic forms are still the matrices' own."""
    full = np.full((8, 8), 0.0005) + 0.002 * np.eye(8)
    weights = Weights(s=0.5, q=[[0.0, 0.01], [1.0, (0.2 * full / 0.002).tolist()]], r=full.tolist())
    scn = coarse(paper, controller="kff", horizon=1.5)
    trace = scn.simulate()
    J = dqlqr.cost(trace, weights, scn.robot)
    assert J == pytest.approx(written_out_cost(trace, weights, scn.robot), rel=1e-12)


# ------------------------------------------------------------ the Crocoddyl problem


def test_problem_cost_on_the_rollout_is_the_runs_J(paper):
    """The two statements of the problem are one: J from the trace == the Crocoddyl problem's
    cost on the same rollout, to 1e-10 relative (with eps = 0; with eps, plus its term)."""
    from dqlqr import ocp

    for scn in (paper, coarse(paper, controller="k")):
        trace = scn.simulate()
        J = dqlqr.cost(trace, scn.weights, scn.robot)
        tc = TrackingCost.from_trace(trace, scn.weights, scn.robot)
        n = tc.n_steps
        xs, us = list(trace.q), list(trace.qdot[:n])
        assert ocp.problem(scn.robot, tc, scn.q0, eps=0.0).calc(xs, us) == pytest.approx(
            J, rel=1e-10
        )
        eps = 1e-4
        reg = tc.step * eps * float(np.sum(trace.qdot[:n] ** 2))
        assert ocp.problem(scn.robot, tc, scn.q0, eps=eps).calc(xs, us) == pytest.approx(
            J + reg, rel=1e-10
        )


def _models(paper):
    """A running node and the terminal node of a problem with a drift, S != 0, Q and R not
    multiples of I8, at a state and control away from the run."""
    from dqlqr import ocp

    weights = Weights(s=[3.0] * 4 + [1.0] * 4, q=[1.0] * 4 + [4.0] * 4, r=[0.01] * 4 + [0.02] * 4)
    drift = BaseDrift(linear=[0.04, -0.03, 0.0], angular=[0.0, 0.0, 0.2])
    scn = dataclasses.replace(
        coarse(paper, horizon=0.3), weights=weights, disturbance=drift, controller_kind="k"
    )
    trace = scn.simulate()
    tc = TrackingCost.from_trace(trace, weights, scn.robot, drift)
    problem = ocp.problem(scn.robot, tc, scn.q0, eps=1e-3)
    return problem, trace


def test_action_model_derivatives_against_numdiff(paper):
    import crocoddyl

    problem, trace = _models(paper)
    rng = np.random.default_rng(7)
    for k in (0, 17, len(problem.runningModels) - 1):
        model = problem.runningModels[k]
        x = trace.q[k] + rng.normal(0.0, 0.05, 6)
        u = trace.qdot[k] + rng.normal(0.0, 0.5, 6)
        nd = crocoddyl.ActionModelNumDiff(model, True)  # Gauss-Newton Hessians, as ours
        d, dn = model.createData(), nd.createData()
        model.calc(d, x, u)
        model.calcDiff(d, x, u)
        nd.calc(dn, x, u)
        nd.calcDiff(dn, x, u)
        assert d.cost == pytest.approx(dn.cost, rel=1e-14)
        np.testing.assert_allclose(d.xnext, dn.xnext, rtol=1e-15)
        for name, rtol in (("Fx", 1e-7), ("Fu", 1e-5), ("Lx", 1e-5), ("Lu", 1e-5)):
            ours, theirs = getattr(d, name), getattr(dn, name)
            assert np.max(np.abs(ours - theirs)) <= rtol * np.max(np.abs(theirs)), name
        for name in ("Lxx", "Lxu", "Luu"):
            ours, theirs = getattr(d, name), getattr(dn, name)
            assert np.max(np.abs(ours - theirs)) <= 1e-6 * np.max(np.abs(theirs)), name
    terminal = problem.terminalModel
    nd = crocoddyl.ActionModelNumDiff(terminal, True)
    d, dn = terminal.createData(), nd.createData()
    x = trace.q[-1] + rng.normal(0.0, 0.05, 6)
    terminal.calc(d, x)
    terminal.calcDiff(d, x)
    nd.calc(dn, x)
    nd.calcDiff(dn, x)
    assert d.cost > 0 and d.cost == pytest.approx(dn.cost, rel=1e-14)
    assert np.max(np.abs(d.Lx - dn.Lx)) <= 1e-5 * np.max(np.abs(dn.Lx))
    assert np.max(np.abs(d.Lxx - dn.Lxx)) <= 1e-6 * np.max(np.abs(dn.Lxx))


def test_gauss_newton_hessian_is_exact_where_the_residual_vanishes(paper):
    """At e = 0, qdot = 0 the left-out curvature terms are zero: the full finite-difference
    Hessian of Crocoddyl equals ours; away from it they differ (the Hessian is Gauss-Newton)."""
    import crocoddyl

    from dqlqr import ocp

    robot, q0 = paper.robot, paper.q0
    scn = dataclasses.replace(
        coarse(paper, horizon=0.1), trajectory=ConstantTrajectory(robot.pose(q0))
    )
    trace = scn.simulate()
    tc = TrackingCost.from_trace(trace, scn.weights, robot)
    model = ocp.problem(robot, tc, q0, eps=1e-3).runningModels[5]
    nd = crocoddyl.ActionModelNumDiff(model, False)
    d, dn = model.createData(), nd.createData()
    for x, u, exact in ((q0, np.zeros(6), True), (q0 + 0.2, np.full(6, 0.5), False)):
        model.calc(d, x, u)
        model.calcDiff(d, x, u)
        nd.calc(dn, x, u)
        nd.calcDiff(dn, x, u)
        err = np.max(np.abs(d.Lxu - dn.Lxu))
        if exact:
            assert d.cost < 1e-30
            assert err <= 1e-6 * np.max(np.abs(d.Luu))
        else:
            assert err > 1e-2 * np.max(np.abs(dn.Lxu))


# ------------------------------------------------------------------- the optimum


def test_reference_held_at_the_start_pose_has_zero_optimum(paper):
    """h_d(t) = h(q0): the arm at rest is optimal, J_opt = 0, from the run and from a start
    that moves the arm away (random controls)."""
    import crocoddyl

    from dqlqr import ocp

    robot, q0 = paper.robot, paper.q0
    scn = dataclasses.replace(
        coarse(paper, horizon=0.5), trajectory=ConstantTrajectory(robot.pose(q0))
    )
    res = dqlqr.optimality(scn)
    assert res.converged
    assert res.run_cost < 1e-30 and res.optimum_cost < 1e-30 and res.gap == 0.0
    tc = TrackingCost.from_trace(res.run, scn.weights, robot)
    solver = crocoddyl.SolverFDDP(ocp.problem(robot, tc, q0))
    us = list(np.random.default_rng(3).normal(0.0, 1.0, (tc.n_steps, 6)))
    start = ocp.problem(robot, tc, q0, eps=0.0).calc(
        list(np.vstack([q0, q0 + np.cumsum(np.array(us) * tc.step, axis=0)])), us
    )
    assert start > 1e-4
    assert solver.solve([q0] * (tc.n_steps + 1), us, 100, False)
    q_opt, qdot_opt = np.array(solver.xs), np.array(solver.us)
    assert tc.rollout(robot, q_opt, qdot_opt) < 1e-12 * start
    np.testing.assert_allclose(q_opt, np.broadcast_to(q0, q_opt.shape), atol=1e-6)


def test_paper_lqr_gap_is_the_issues_figure(paper):
    """On the paper scenario (1 ms grid), warm-started from the LQR r = 0.001 run: converged,
    J_opt below J_run, and the gap 0.08% +- 0.005 percentage points."""
    res = dqlqr.optimality(paper)
    assert res.converged and res.iterations <= 5
    assert res.optimum_cost <= res.run_cost
    assert res.gap == pytest.approx(ISSUE_GAP, abs=GAP_TOL)
    assert res.run_cost == pytest.approx(dqlqr.cost(res.run, paper.weights, paper.robot))
    # the optimum is a rollout: q_{k+1} = q_k + tau qdot_k
    q, qdot = res.optimum.q, res.optimum.qdot
    np.testing.assert_allclose(q[1:], q[:-1] + paper.step * qdot[:-1], rtol=0, atol=1e-12)
    assert res.optimum_cost == pytest.approx(
        TrackingCost.from_trace(res.run, paper.weights, paper.robot).rollout(paper.robot, q, qdot),
        rel=1e-12,
    )
    report = res.to_json()
    assert report["run"]["error"] == pytest.approx(dqlqr.metrics(paper.simulate())["error"])


@pytest.mark.parametrize("controller, r", [("lqr", 0.1), ("lqr", 0.05), ("k", None), ("kff", None)])
def test_optimum_never_above_the_warm_start(paper, controller, r):
    res = dqlqr.optimality(coarse(paper, controller=controller, r=r))
    assert res.converged
    assert res.optimum_cost <= res.run_cost
    assert res.gap >= 0.0
    # the regulariser is small: the objective is J_opt plus a fraction of a percent
    assert res.optimum_cost <= res.objective <= 1.01 * res.optimum_cost


def test_progress_reports_the_run_and_the_iterations(paper):
    calls = []
    res = dqlqr.optimality(
        coarse(paper, horizon=1.0), progress=lambda *a: calls.append(a), max_iterations=50
    )
    assert ("simulate", 100, 100) in calls
    solver = [c for c in calls if c[0] == "optimise"]
    assert solver[-1] == ("optimise", res.iterations, 50)
    assert [c[1] for c in solver] == sorted(c[1] for c in solver)


def test_bad_options_are_refused_before_any_work(paper):
    for kw, key in (
        ({"eps": -1.0}, "eps"),
        ({"eps": float("nan")}, "eps"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"tolerance": 0.0}, "tolerance"),
    ):
        with pytest.raises(InputError, match=f"^{key}: expected"):
            dqlqr.optimality(paper, **kw)


def test_a_cold_start_finds_the_warm_starts_optimum(paper):
    scn = coarse(paper, horizon=1.0)
    warm, cold = dqlqr.optimality(scn), dqlqr.optimality(scn, cold=True)
    assert warm.converged and cold.converged
    assert cold.iterations > warm.iterations
    assert cold.optimum_cost == pytest.approx(warm.optimum_cost, rel=1e-6)
    np.testing.assert_allclose(cold.optimum.q, warm.optimum.q, atol=1e-3)


def test_an_arm_with_a_continuous_joint_is_refused_before_any_work(paper, tmp_path):
    text = (dqlqr.robot.urdf_dir() / "comau_smart_six.urdf").read_text()
    urdf = tmp_path / "comau_continuous.urdf"
    urdf.write_text(
        text.replace('name="joint_4" type="revolute"', 'name="joint_4" type="continuous"')
    )
    arm = dqlqr.load_robot(urdf=urdf, frame="tool")
    q0 = np.concatenate([paper.q0[:3], [1.0, 0.0], paper.q0[4:]])
    scn = dataclasses.replace(paper, robot=arm, q0=q0)
    with pytest.raises(InputError, match=r"nq == nv.*nq = 7, nv = 6"):
        dqlqr.optimality(scn)


# -------------------------------------------------------------------- command line


def cli(args):
    from dqlqr_cli.app import app

    result = CliRunner().invoke(app, args)
    return result.exit_code, result.stdout, result.stderr


def test_cli_json_is_exactly_the_documented_object():
    code, out, err = cli(["optimality", "--step", "0.01", "--horizon", "1", "--json"])
    assert code == 0, err
    report = json.loads(out)
    assert set(report) == {"run", "optimum", "gap", "seconds", "compared"}
    assert set(report["run"]) == {"cost", "error", "velocity"}
    assert set(report["optimum"]) == {"cost", "error", "velocity", "iterations", "converged"}
    assert report["optimum"]["converged"] is True
    assert report["compared"] == {
        "optimum": "the kinematic, unconstrained problem (qdot as controls, no limits, no plant)",
        "run_only": [],  # the paper's run is of that problem
    }
    assert report["optimum"]["cost"] <= report["run"]["cost"]
    gap = (report["run"]["cost"] - report["optimum"]["cost"]) / report["run"]["cost"]
    assert report["gap"] == pytest.approx(gap, rel=1e-12)


def test_cli_simulate_json_reports_the_cost(paper):
    code, out, err = cli(["simulate", "--step", "0.01", "--controller", "kff", "--json"])
    assert code == 0, err
    trace = coarse(paper, controller="kff").simulate()
    assert json.loads(out)["cost"] == pytest.approx(
        written_out_cost(trace, paper.weights, paper.robot), rel=1e-12
    )


def test_cli_not_converged_exits_1_and_writes_no_plot(tmp_path):
    fig = tmp_path / "opt.png"
    code, out, err = cli(
        ["optimality", "--step", "0.01", "--max-iterations", "1", "--plot", str(fig)]
    )
    assert code == 1
    assert "did NOT converge in 1 iterations" in out
    assert err.startswith("dqlqr: error: the solver did not converge in 1 iterations")
    assert not fig.exists() and list(tmp_path.iterdir()) == []


def test_cli_plot_and_text(tmp_path):
    fig = tmp_path / "opt.png"
    code, out, err = cli(["optimality", "--step", "0.01", "--horizon", "1", "--plot", str(fig)])
    assert code == 0, err
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "gap (J_run - J_opt) / J_run = " in out and "converged in" in out


def test_cli_without_crocoddyl_says_how_to_install(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "crocoddyl", None)  # import crocoddyl now raises
    with pytest.raises(MissingExtra, match=r'pip install "dqlqr\[optimal\]"'):
        dqlqr.optimality(dqlqr.load_scenario("paper"))
    code, out, err = cli(["optimality", "--plot", str(tmp_path / "f.png")])
    assert code == 2 and out == ""
    assert err.startswith("dqlqr: error: the optimality study needs Crocoddyl")
    assert 'pip install "dqlqr[optimal]"' in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
