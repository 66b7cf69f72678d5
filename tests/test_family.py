"""The DQ-LQR family (issue 30): the feed-forward law and the rate-penalised law, checked against
ground truth from outside the planner.

- Optimality on the linear error model ``de/dt = A e + u + c`` (``du/dt = w`` for the rate law):
  the finite-horizon problem of each member discretised on the 1 ms grid by trapezoidal
  collocation and solved as one sparse KKT system (``scipy.sparse.linalg.spsolve``), against
  the schedule's law closed on the same linear model (Heun on the grid, second order as the
  collocation is).
- A second implementation of the rate law: its own 16x16 Riccati right-hand side written from
  the equations (scipy's ``solve_ivp``) and its own closed loop, on the UR5.
- The per-step change bound of the rate law (below), on random references and starts.
- The paper's weights: schedules and runs bit for bit those of the code before the family
  (``tests/test_paper.py``, ``tests/test_golden.py`` and ``tests/test_lqr.py`` hold them too).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import dqlqr
from dqlqr import dualquat as dq
from dqlqr.errors import ScheduleError, WeightsError
from dqlqr.planner.dynamics import error_dynamics
from reference_motion import UR5_Q0, ur5_motion, wobble

TAU = 1e-3

#: The members checked against the KKT solve: (r, rate weight W, feedforward).
MEMBERS = {
    "paper": (0.001, None, False),
    "feedforward": (0.001, None, True),
    "rate": (0.001, 1e-5, False),
    "rate+feedforward": (0.001, 1e-5, True),
}


def _weights(r: float, rate: float | None, ff: bool) -> dqlqr.Weights:
    return dqlqr.Weights.paper(r).replace(rate=rate, feedforward=ff)


@pytest.fixture(scope="module")
def paper_model(comau):
    """The paper's run on its linear error model: grid, ``A``, ``c`` and the start error."""
    scn = dqlqr.load_scenario("paper")
    t = np.arange(round(scn.horizon / TAU) + 1) * TAU
    e0 = dq.ONE - dq.mul(dq.conj(comau.pose(np.array(scn.q0))), scn.trajectory.sample(0.0)[0])
    A, c = error_dynamics(*scn.trajectory.sample(t))
    return scn, t, A, c, e0


def _trapezoid(n1: int) -> np.ndarray:
    wt = np.full(n1, TAU)
    wt[0] = wt[-1] = TAU / 2
    return wt


def _blocks(mats: np.ndarray) -> sp.csr_matrix:
    """A block-diagonal sparse matrix of the (K, 8, 8) ``mats``."""
    k = mats.shape[0]
    rows = np.repeat(np.arange(k * 8), 8)
    cols = (np.arange(k)[:, None, None] * 8 + np.arange(8)[None, None, :]).repeat(8, 1).ravel()
    return sp.csr_matrix((mats.ravel(), (rows, cols)), shape=(8 * k, 8 * k))


def kkt_solve(A, c, Q, R, W, S, e0, ff):
    """The discretised problem as one KKT system: nodes ``k = 0..N`` hold ``e_k``, ``u_k`` (and
    ``w_k``); minimise ``sum_k wt_k (e'Qe + v'Rv [+ w'Ww]) / 2 + e_N' S e_N / 2`` (``v = u + c``
    for the feed-forward law, else ``u``; trapezoid weights ``wt``) subject to
    ``e_{k+1} - e_k = tau/2 (A e + u + c)_k + tau/2 (A e + u + c)_{k+1}``, ``e_0`` given, and for
    the rate law ``u_{k+1} - u_k = tau/2 (w_k + w_{k+1})``, ``u_0 = 0`` (from rest)."""
    n1 = A.shape[0]
    rate = W is not None
    wt = _trapezoid(n1)[:, None, None]
    hq = wt * Q
    hq[-1] = hq[-1] + S
    parts = [_blocks(hq), _blocks(wt * R)] + ([_blocks(wt * W)] if rate else [])
    H = sp.block_diag(parts, format="csr")
    nx = H.shape[0]
    g = np.zeros(nx)
    if ff:
        g[8 * n1 : 16 * n1] = (wt * R @ c[..., None]).ravel()
    eye = np.broadcast_to(np.eye(8), (n1, 8, 8))
    shift = sp.diags([np.ones(n1 - 1)], [1], shape=(n1 - 1, n1))
    first = sp.diags([np.ones(n1 - 1)], [0], shape=(n1 - 1, n1))
    half = 0.5 * TAU
    # dynamics rows k = 0..N-1: (I - h A_{k+1}) e_{k+1} - (I + h A_k) e_k - h (u_k + u_{k+1})
    Ee = sp.kron(shift, sp.eye(8)) @ _blocks(eye - half * A) - sp.kron(first, sp.eye(8)) @ _blocks(
        eye + half * A
    )
    Eu = -half * sp.kron(shift + first, sp.eye(8))
    start = sp.hstack([sp.eye(8, 8 * n1), sp.csr_matrix((8, 8 * n1))])
    rows = [sp.hstack([Ee, Eu]), start]
    d = [half * (c[:-1] + c[1:]).ravel(), e0]
    if rate:
        zero = sp.csr_matrix((8 * (n1 - 1), 8 * n1))
        rows = [sp.hstack([r, sp.csr_matrix((r.shape[0], 8 * n1))]) for r in rows]
        Uu = sp.kron(shift - first, sp.eye(8))
        Uw = -half * sp.kron(shift + first, sp.eye(8))
        rows.append(sp.hstack([zero, Uu, Uw]))
        rows.append(sp.hstack([sp.csr_matrix((8, 8 * n1)), sp.eye(8, 8 * n1),
                               sp.csr_matrix((8, 8 * n1))]))  # fmt: skip
        d += [np.zeros(8 * (n1 - 1)), np.zeros(8)]
    C = sp.vstack(rows, format="csr")
    K = sp.bmat([[H, C.T], [C, None]], format="csc")
    x = sp.linalg.spsolve(K, np.concatenate([-g, *d]))[:nx]
    e, u = x[: 8 * n1].reshape(n1, 8), x[8 * n1 : 16 * n1].reshape(n1, 8)
    return e, u, (x[16 * n1 :].reshape(n1, 8) if rate else None)


def trapezoid_cost(e, u, w, Q, R, W, S, c, ff):
    wt = _trapezoid(e.shape[0])
    v = u + c if ff else u
    run = np.einsum("ki,kij,kj->k", e, Q, e) + np.einsum("ki,kij,kj->k", v, R, v)
    if w is not None:
        run = run + np.einsum("ki,kij,kj->k", w, W, w)
    return 0.5 * float(wt @ run) + 0.5 * float(e[-1] @ S @ e[-1])


def linear_closed_loop(schedule, A, c, e0):
    """The schedule's continuous law on the linear model by Heun's method on its grid:
    ``u = -(R^-1 P e + f)`` (paper, feed-forward) or ``du/dt = w = -(W^-1 [P_ue P_uu] z + f)``."""
    K, f = schedule.gains(slice(None)), schedule.feedforward
    rate = schedule.rate

    def rhs(k, z):
        if rate:
            w = -(K[k] @ z + f[k])
            return np.concatenate([A[k] @ z[:8] + z[8:] + c[k], w]), z[8:], w
        u = -(K[k] @ z + f[k])
        return A[k] @ z + u + c[k], u, None

    z = np.concatenate([e0, np.zeros(8)]) if rate else e0.copy()
    n1 = A.shape[0]
    es, us, ws = np.empty((n1, 8)), np.empty((n1, 8)), np.empty((n1, 8))
    for k in range(n1):
        dz, u, w = rhs(k, z)
        es[k], us[k] = z[:8], u
        if rate:
            ws[k] = w
        if k == n1 - 1:
            break
        dz2, _, _ = rhs(k + 1, z + TAU * dz)
        z = z + 0.5 * TAU * (dz + dz2)
    return es, us, (ws if rate else None)


@pytest.mark.parametrize("member", list(MEMBERS))
def test_schedule_is_the_optimum_of_the_kkt_system(paper_model, member):
    """Cost within 0.1% and command within 1e-3 (relative, 2-norm over the run) of the KKT
    solution, for the schedule from lsoda; measured: cost 2e-7 .. 7e-6, command 8e-6 .. 3e-4
    (the paper's law, whose command jumps at t = 0, the largest)."""
    scn, t, A, c, e0 = paper_model
    r, rate, ff = MEMBERS[member]
    w = _weights(r, rate, ff)
    Q, R = w.q.at(t), w.r.at(t)
    W = None if w.rate is None else w.rate.at(t)
    ek, uk, wk = kkt_solve(A, c, Q, R, W, w.S, e0, ff)
    s = dqlqr.plan(scn.trajectory, w, horizon=scn.horizon, step=TAU, solver="lsoda")
    ec, uc, wc = linear_closed_loop(s, A, c, e0)
    jk = trapezoid_cost(ek, uk, wk, Q, R, W, w.S, c, ff)
    jc = trapezoid_cost(ec, uc, wc, Q, R, W, w.S, c, ff)
    assert abs(jc - jk) <= 1e-3 * jk
    assert np.linalg.norm(uc - uk) <= 1e-3 * np.linalg.norm(uk)


def test_three_solvers_agree_on_the_16_state_plan(paper_model):
    """euler, rk4 and lsoda solve the same 16x16 equations: rk4 and lsoda agree to 1e-7 of P's
    size, euler (first order) to 2% at 1 ms."""
    scn, *_ = paper_model
    w = _weights(0.001, 1e-5, True)
    plans = {s: dqlqr.plan(scn.trajectory, w, horizon=1.0, step=TAU, solver=s) for s in
             ("euler", "rk4", "lsoda")}  # fmt: skip
    scale = np.abs(plans["lsoda"].P).max()
    assert np.abs(plans["rk4"].P - plans["lsoda"].P).max() <= 1e-7 * scale
    assert np.abs(plans["euler"].P - plans["lsoda"].P).max() <= 2e-2 * scale
    assert plans["lsoda"].P.shape == (1001, 16, 16) and plans["lsoda"].xi.shape == (1001, 16)


# ------------------------------------------------------------ a second implementation (UR5)


def _own_rate_plan(trajectory, q, r, wr, horizon):
    """``P (N+1, 16, 16)``, ``xi (N+1, 16)`` of the rate law written from its equations:
    ``z = [e; u]``, ``A_z = [[A, I], [0, 0]]``, ``B = [0; I]``, ``c_z = [c; 0]``,
    ``dP/dt = -P A_z - A_z' P + P B W^-1 B' P - diag(Q, R)``,
    ``dxi/dt = -A_z' xi + P B W^-1 B' xi - P c_z``, ``P(t_f) = 0``, ``xi(t_f) = 0``."""
    from scipy.integrate import solve_ivp

    B = np.vstack([np.zeros((8, 8)), np.eye(8)])
    M = B @ B.T / wr
    Qz = np.diag(np.r_[np.full(8, q), np.full(8, r)])

    def rhs(t, y):
        h_d, dh_d = trajectory.sample(t)
        g = dq.mul(dq.conj(h_d), dh_d)
        Az = np.zeros((16, 16))
        Az[:8, :8] = dq.hminus(g)
        Az[:8, 8:] = np.eye(8)
        cz = np.r_[-g, np.zeros(8)]
        P, xi = y[:256].reshape(16, 16), y[256:]
        dP = -P @ Az - Az.T @ P + P @ M @ P - Qz
        return np.r_[dP.ravel(), -Az.T @ xi + P @ M @ xi - P @ cz]

    n = round(horizon / TAU)
    t = np.arange(n + 1) * TAU
    sol = solve_ivp(rhs, (horizon, 0.0), np.zeros(272), method="DOP853", t_eval=t[::-1],
                    rtol=1e-11, atol=1e-13)  # fmt: skip
    assert sol.success
    y = sol.y.T[::-1]
    return y[:, :256].reshape(-1, 16, 16), y[:, 256:]


def test_second_implementation_of_the_rate_law_on_the_ur5():
    """The rate law's closed loop on the UR5 (the tests' wobble reference, 1 s): Err. and Vel.
    within 1e-6 of a second implementation (its own Riccati right-hand side, its own loop)."""
    robot = dqlqr.load_robot("ur5")
    traj, horizon, q, r, wr = ur5_motion(), 1.0, 1.0, 0.001, 1e-4
    w = dqlqr.Weights(s=0.0, q=q, r=r, rate=wr)
    s = dqlqr.plan(traj, w, horizon=horizon, step=TAU, solver="lsoda", rtol=1e-11, atol=1e-13)
    tr = dqlqr.simulate(robot, UR5_Q0, traj, dqlqr.LQRController(s), horizon=horizon, step=TAU)
    P, xi = _own_rate_plan(traj, q, r, wr, horizon)
    # the loop: u_k = u_{k-1} + tau w_k, w_k = -W^-1 [0 I] (P_k [e_k; u_{k-1}] + xi_k)
    sign = tr.meta["reference_sign"]
    t = tr.t
    h_d = sign * traj.sample(t)[0]
    qk, u_prev, fk = np.array(UR5_Q0), np.zeros(8), None
    err = vel = 0.0
    for k in range(t.size - 1):
        h, J = robot.pose_and_jacobian(qk, side_of=fk)
        fk = h
        e = dq.ONE - dq.mul(dq.conj(h), h_d[k])
        wk = -(P[k, 8:] @ np.r_[e, u_prev] + xi[k, 8:]) / wr
        u = u_prev + TAU * wk
        N = dq.hminus(h_d[k]) @ np.diag([1, -1, -1, -1, 1, -1, -1, -1]) @ J
        qdot = np.linalg.lstsq(N, -u, rcond=None)[0]
        qk = qk + TAU * qdot  # the UR5's joints are all revolute: integrate is a sum
        err += TAU * np.linalg.norm(e)
        vel += TAU * np.linalg.norm(u)
        u_prev = u
    m = tr.meta["metrics"]
    assert m["error"] == pytest.approx(err, abs=1e-6)
    assert m["velocity"] == pytest.approx(vel, abs=1e-6)
    paper = dqlqr.LQRController(dqlqr.plan(traj, dqlqr.Weights(0.0, q, r), horizon=1.0, step=TAU))
    plain = dqlqr.simulate(robot, UR5_Q0, traj, paper, horizon=horizon, step=TAU)
    assert m["peak_command_rate"] < 0.2 * plain.meta["metrics"]["peak_command_rate"]


# ------------------------------------------------------------ the per-step change bound


def test_rate_law_change_per_step_is_bounded_by_w(comau):
    r"""The bound: the rate law minimises ``J = 1/2 int (e'Qe + u'Ru + w'Ww) dt``, so along its
    run ``tau/2 w_k' W w_k <= J <= J_hold``, where ``J_hold`` is the cost of holding the command
    at ``u_{-1} = 0`` (``w = 0``: ``1/2 int e'Qe dt`` of the uncontrolled ``de/dt = A e + c``),
    an upper bound of the optimum. Hence

    .. math:: \|u_k - u_{k-1}\| = \tau \|w_k\| \le \sqrt{2 \tau J_{hold} / \lambda_{min}(W)}.

    Checked on the linear model (where the law is the optimum, up to the sampling of the loop:
    a margin of 1% on ``J``), and on the arm that the run is finite, on random wobble
    references (radius, swing, start orientation) and random starts (0.15 rad about the
    reference's), with ``W`` spread over two decades."""
    rng = np.random.default_rng(30)
    q_ref = np.array([0.0, 0.0, -np.pi / 2, 0.0, np.pi / 2, 0.0])
    horizon = 0.5
    t = np.arange(round(horizon / TAU) + 1) * TAU
    for _ in range(4):
        h_ref = comau.pose(q_ref + rng.uniform(-0.3, 0.3, 6))
        traj = wobble(h_ref[:4], dq.translation(h_ref), rng.uniform(0.02, 0.15), rng.uniform(0, 1))
        q0 = q_ref + rng.uniform(-0.15, 0.15, 6)
        wr = 10.0 ** rng.uniform(-6, -4)
        w = dqlqr.Weights(s=0.0, q=1.0, r=0.001, rate=wr)
        s = dqlqr.plan(traj, w, horizon=horizon, step=TAU)
        tr = dqlqr.simulate(comau, q0, traj, dqlqr.LQRController(s), horizon=horizon, step=TAU)
        assert np.isfinite(tr.u).all() and np.isfinite(tr.q).all()
        # the linear model from the same start error
        A, c = error_dynamics(*(tr.meta["reference_sign"] * x for x in traj.sample(t)))
        e0 = tr.e[0]
        e, j_hold = e0.copy(), 0.0
        for k in range(t.size - 1):
            j_hold += 0.5 * TAU * float(e @ e)
            e = e + TAU * (A[k] @ e + c[k])
        G, U, f = s.rate_law(slice(None), TAU)
        e, up = e0.copy(), np.zeros(8)
        jumps = []
        for k in range(t.size - 1):
            u = -(G[k] @ e + U[k] @ up + f[k])
            jumps.append(np.linalg.norm(u - up))
            e, up = e + TAU * (A[k] @ e + u + c[k]), u
        bound = np.sqrt(2 * TAU * 1.01 * j_hold / wr)
        assert max(jumps) <= bound
        assert tr.meta["metrics"]["peak_command_rate"] * TAU <= bound


# ------------------------------------------------------------ bit for bit, files, errors


def test_members_off_are_the_paper_law_bit_for_bit(paper_model):
    """``rate`` absent and ``feedforward`` false: the same weights, the same schedule."""
    scn, *_ = paper_model
    w = dqlqr.Weights.paper(0.001)
    assert w.replace(rate=None, feedforward=False) == w
    assert w.describe() == {"s": 0.0, "q": [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]], "r": 0.001}
    a = dqlqr.plan(scn.trajectory, w, horizon=0.3, step=TAU)
    b = dqlqr.plan(scn.trajectory, w.replace(feedforward=False), horizon=0.3, step=TAU)
    assert np.array_equal(a.P, b.P) and np.array_equal(a.xi, b.xi)
    assert a.meta["weights_hash"] == b.meta["weights_hash"] and a.offset is None


def test_feedforward_law_is_u_minus_c_minus_gain(paper_model):
    """The feed-forward law: ``xi = 0`` and ``u = -c - R^-1 P e``, its ``P`` the paper's."""
    scn, _, _, c, _ = paper_model
    w = dqlqr.Weights.paper(0.001)
    a = dqlqr.plan(scn.trajectory, w, horizon=0.3, step=TAU)
    f = dqlqr.plan(scn.trajectory, w.replace(feedforward=True), horizon=0.3, step=TAU)
    assert np.array_equal(a.P, f.P) and not np.any(f.xi)
    e = np.random.default_rng(1).normal(size=(301, 8))
    assert np.allclose(f.commands(e), -(c[:301] + 1000.0 * (f.P @ e[..., None])[..., 0]),
                       rtol=1e-12, atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("member", ["feedforward", "rate+feedforward"])
def test_family_schedule_file_round_trip(tmp_path, paper_model, member):
    scn, *_ = paper_model
    w = _weights(*MEMBERS[member])
    s = dqlqr.plan(scn.trajectory, w, horizon=0.2, step=TAU)
    back = dqlqr.Schedule.load(s.save(tmp_path / "s.npz"))
    assert np.array_equal(back.P, s.P) and np.array_equal(back.feedforward, s.feedforward)
    assert back.rate == s.rate and back.meta["weights"] == w.describe()
    back.check_matches(scn.trajectory, w, TAU, 0.2)
    with pytest.raises(ScheduleError, match="weights differ"):
        back.check_matches(scn.trajectory, dqlqr.Weights.paper(0.001), TAU, 0.2)


def test_batched_rate_runs_equal_runs_alone(comau, paper_model):
    """The rate law's state is the loop's per-run record: a batch of three (two rate laws and
    the paper's) equals each run done alone."""
    scn, *_ = paper_model
    ws = [_weights(0.001, 1e-5, False), _weights(0.001, 1e-4, True), dqlqr.Weights.paper(0.001)]
    ctrls = [dqlqr.LQRController(dqlqr.plan(scn.trajectory, w, horizon=0.3, step=TAU)) for w in ws]
    batch = dqlqr.simulate_many(comau, scn.q0, scn.trajectory, ctrls, horizon=0.3, step=TAU)
    for c, tr in zip(ctrls, batch, strict=True):
        alone = dqlqr.simulate(comau, scn.q0, scn.trajectory, c, horizon=0.3, step=TAU)
        assert np.abs(alone.u - tr.u).max() <= 1e-12


def test_bad_rate_weight_and_grid():
    with pytest.raises(WeightsError, match="rate"):
        dqlqr.Weights(rate=0.0)
    with pytest.raises(WeightsError, match="feedforward"):
        dqlqr.Weights(feedforward="yes")  # type: ignore[arg-type]
    traj = dqlqr.load_scenario("paper").trajectory
    s = dqlqr.plan(traj, dqlqr.Weights.paper(0.001).replace(rate=1e-5), horizon=0.2, step=TAU)
    with pytest.raises(ScheduleError, match="own grid"):
        dqlqr.LQRController(s).check_grid(100, 2 * TAU)


# ------------------------------------------------------------ everywhere a law goes

SHORT = """[robot]
name = "comau_smart_six"
q0 = [0.0, 0.0, -1.5707963267948966, 0.0, 1.5707963267948966, 0.0]
[time]
horizon = 0.3
[weights]
{weights}
[controller]
{controller}
"""


def _write(tmp_path, weights="", controller="", name="s.toml"):
    path = tmp_path / name
    path.write_text(SHORT.format(weights=weights, controller=controller))
    return path


def test_scenario_keys_and_cli_options_choose_the_member(tmp_path):
    import json

    from cli_runner import run_cli

    scn = dqlqr.load_scenario(_write(tmp_path, "rate = 1e-5", "feedforward = true"))
    assert scn.weights.rate is not None and scn.weights.feedforward
    direct = dqlqr.simulate(scn.robot, scn.q0, scn.trajectory, dqlqr.LQRController(scn.plan()),
                            horizon=0.3, step=TAU)  # fmt: skip
    code, out, _ = run_cli(["simulate", "s.toml", "--json"], tmp_path)
    assert code == 0
    got = json.loads(out)
    assert got["rate_weight"] == 1e-5 and got["feedforward"] is True
    assert got["metrics"]["error"] == direct.meta["metrics"]["error"]
    assert got["metrics"]["peak_command_rate"] == direct.meta["metrics"]["peak_command_rate"]
    # the same member from the command line on a plain scenario
    plain = _write(tmp_path, name="plain.toml")
    code, out, _ = run_cli(["simulate", plain.name, "--rate-weight", "1e-5", "--feedforward",
                            "--json"], tmp_path)  # fmt: skip
    assert code == 0 and json.loads(out)["metrics"] == got["metrics"]
    # plan -> file -> simulate --schedule: the schedule records the member
    code, _, _ = run_cli(["plan", "s.toml", "-o", "p.npz"], tmp_path)
    assert code == 0 and dqlqr.Schedule.load(tmp_path / "p.npz").rate
    code, out, _ = run_cli(["simulate", "s.toml", "--schedule", "p.npz", "--json"], tmp_path)
    assert code == 0 and json.loads(out)["metrics"] == got["metrics"]
    code, _, err = run_cli(["simulate", plain.name, "--schedule", "p.npz"], tmp_path)
    assert code == 2 and "rate" in err
    # bad input: exit 2, naming the field
    code, _, err = run_cli(["simulate", plain.name, "--rate-weight", "-1"], tmp_path)
    assert code == 2 and "rate-weight" in err
    code, _, err = run_cli(["simulate", plain.name, "--controller", "k", "--feedforward"],
                           tmp_path)  # fmt: skip
    assert code == 2 and "--feedforward" in err
    bad = _write(tmp_path, "rate = 0.0", name="bad.toml")
    with pytest.raises(dqlqr.DqlqrError, match=r"\[weights\] rate"):
        dqlqr.load_scenario(bad)
    bad = _write(tmp_path, "", 'kind = "kff"\nfeedforward = true', name="bad.toml")
    with pytest.raises(dqlqr.DqlqrError, match=r"\[controller\] feedforward"):
        dqlqr.load_scenario(bad)


def test_sweep_over_the_rate_weight_batches_and_equals_single_runs(tmp_path):
    path = _write(tmp_path)
    table = dqlqr.sweep(path, over={"weights.rate": [1e-5, 1e-4],
                                    "controller.feedforward": [True, False]})  # fmt: skip
    scn = dqlqr.load_scenario(path)
    assert len(table["error"]) == 4
    for i in range(4):
        row = {k: table[k][i] for k in table}
        ff = row["controller.feedforward"] in (True, "true")
        w = scn.weights.replace(rate=float(row["weights.rate"]), feedforward=ff)
        s = dqlqr.plan(scn.trajectory, w, horizon=0.3, step=TAU)
        one = dqlqr.simulate(scn.robot, scn.q0, scn.trajectory, dqlqr.LQRController(s),
                             horizon=0.3, step=TAU)  # fmt: skip
        assert float(row["error"]) == pytest.approx(one.meta["metrics"]["error"], rel=1e-12)
        assert float(row["peak_command_rate"]) == pytest.approx(
            one.meta["metrics"]["peak_command_rate"], rel=1e-9
        )


@pytest.mark.parametrize("member", ["feedforward", "rate+feedforward"])
def test_receding_horizon_with_the_whole_window_is_the_full_plan(tmp_path, member):
    """A window as long as the horizon replans the tail of the full problem: the run equals
    the full-horizon run of the same member (to 1e-9)."""
    _, rate, ff = MEMBERS[member]
    weights = f"rate = {rate}" if rate else ""
    scn = dqlqr.load_scenario(_write(tmp_path, weights, f"feedforward = {str(ff).lower()}\n"
                                     "window = 0.3\nreplan = 0.05"))  # fmt: skip
    receding = scn.simulate()
    full = dqlqr.simulate(scn.robot, scn.q0, scn.trajectory, dqlqr.LQRController(scn.plan()),
                          horizon=0.3, step=TAU)  # fmt: skip
    assert np.abs(receding.u - full.u).max() <= 1e-9


def test_live_cycle_plays_the_rate_law_as_the_offline_loop(tmp_path):
    """The live loop's cycle (the offline step, at the arm's time) keeps the rate law's last
    command: fed the offline run's joint positions at the grid times, it gives its commands;
    with the arm's last joint command ``qdot`` before the run, ``u_(-1) = -N qdot``."""
    from dqlqr.live.runner import Cycle

    scn = dqlqr.load_scenario(_write(tmp_path, "rate = 1e-5"))
    ctrl = scn.controller()
    offline = scn.simulate()
    cycle = Cycle(scn, ctrl, 0.3, TAU, 301)
    for k in range(5):
        step = cycle(k, k * TAU, offline.q[k])[0]
        assert np.abs(-step.b - offline.u[k]).max() <= 1e-12
    cycle = Cycle(scn, ctrl, 0.3, TAU, 301)
    qdot = np.linspace(-0.2, 0.3, 6)
    cycle.start_qdot = qdot
    step = cycle(0, 0.0, np.array(scn.q0))[0]
    u_before = -step.N @ qdot
    G, U, f = ctrl.schedule.rate_law(slice(0, 1), TAU)
    assert np.allclose(-step.b, -(G[0] @ step.e + U[0] @ u_before + f[0]), atol=1e-12)
    # between the grid points: the law linear in t, exact at them
    GF, f_mid = ctrl.law_at(2.5 * TAU, None, None)
    G, U, f = ctrl.schedule.rate_law(slice(2, 4), TAU)
    assert np.allclose(GF[:, :8], 0.5 * (G[0] + G[1]), atol=1e-14)
    assert np.allclose(GF[:, 16:], 0.5 * (U[0] + U[1]), atol=1e-14)
    assert np.allclose(f_mid, 0.5 * (f[0] + f[1]), atol=1e-14)


def test_run_cost_has_the_members_terms(tmp_path):
    """``J`` of a rate-law run: ``tau sum (e'Qe + u_arm'R u_arm + w'Ww) + e_N'S e_N``, with
    ``w_k = (u_arm,k - u_arm,k-1) / tau``; of a feed-forward run: R on ``u_arm + c``."""
    for weights, ctl in (("rate = 1e-5", ""), ("", "feedforward = true")):
        scn = dqlqr.load_scenario(_write(tmp_path, weights, ctl))
        tr = scn.simulate()
        w = scn.weights
        t, n = tr.t, tr.t.size - 1
        v = tr.u_arm[:n]
        if w.feedforward:
            v = v + error_dynamics(*scn.trajectory.sample(t[:n]))[1]
        run = np.einsum("ki,kij,kj->", tr.e[:n], w.q.at(t[:n]), tr.e[:n])
        run += np.einsum("ki,kij,kj->", v, w.r.at(t[:n]), v)
        if w.rate is not None:
            rate = np.diff(tr.u_arm[:n], axis=0, prepend=np.zeros((1, 8))) / TAU
            run += np.einsum("ki,kij,kj->", rate, w.rate.at(t[:n]), rate)
        assert tr.meta["cost"] == pytest.approx(TAU * run, rel=1e-12)


def test_frontier_in_three_dimensions(tmp_path):
    """A sweep of the rate weight: the frontier's smoothness panel, and its non-dominated
    points in (Err., Vel., peak command rate) exactly those no point beats on all three."""
    from dqlqr.studies.results import frontier_points
    from dqlqr.viz.frontier import plot_frontier

    over = {"weights.r": [0.01, 0.001], "weights.rate": [1e-6, 1e-4],
            "controller.kind": ["lqr", "k", "kff"]}  # fmt: skip
    table = dqlqr.sweep(_write(tmp_path), over=over)
    points = frontier_points(table)
    assert len(points) == 6
    for p in points:
        a = (p.error, p.velocity, p.command_rate)
        beaten = any(
            all(y <= x for x, y in zip(a, (q.error, q.velocity, q.command_rate), strict=True))
            and (q.error, q.velocity, q.command_rate) != a
            for q in points
        )
        assert p.nondominated_3d == (not beaten)
    assert all(p.nondominated_3d for p in points if p.nondominated)  # 2-d front is in the 3-d
    fig = plot_frontier(table, tmp_path / "f.png")
    assert len(fig.axes) == 2 and "smoothness" in fig.axes[1].get_xlabel()
    assert len(plot_frontier(table, smoothness=None).axes) == 2  # the family's sweep: by default


def test_optimality_with_the_members_cost(tmp_path):
    """The nonlinear problem of the family's cost (Crocoddyl): its action model's derivatives
    against Crocoddyl's finite differences, its cost on the run's rollout the run's ``J``, and
    FDDP's optimum at most the run's cost (the gap, stated in the docs)."""
    crocoddyl = pytest.importorskip("crocoddyl")
    from dqlqr import ocp
    from dqlqr.cost import TrackingCost, kinematics
    from dqlqr.optimality import optimality

    scn = dqlqr.load_scenario(_write(tmp_path, "rate = 1e-4", "feedforward = true"))
    scn = scn.with_overrides(step=0.01)
    result = optimality(scn)
    trace = result.run
    assert result.run_cost == pytest.approx(trace.meta["cost"], rel=1e-12)
    assert result.converged and result.optimum_cost <= result.run_cost
    fk, _ = kinematics(scn.robot, trace.q)
    tracking = TrackingCost.for_run(trace, scn.weights, fk, None, scn.trajectory)
    problem = ocp.problem(scn.robot, tracking, scn.q0, eps=0.0)  # J exactly
    n = tracking.n_steps
    prev = np.vstack((np.zeros(8), trace.u_arm[:n]))
    xs = [np.concatenate((q, p)) for q, p in zip(trace.q, prev, strict=True)]
    assert problem.calc(xs, list(trace.qdot[:n])) == pytest.approx(result.run_cost, rel=1e-9)
    rng = np.random.default_rng(3)
    for k in (0, 11, n - 1):
        model = problem.runningModels[k]
        x = xs[k] + rng.normal(0.0, 0.05, 14)
        u = trace.qdot[k] + rng.normal(0.0, 0.5, 6)
        nd = crocoddyl.ActionModelNumDiff(model, True)
        d, dn = model.createData(), nd.createData()
        model.calc(d, x, u)
        model.calcDiff(d, x, u)
        nd.calc(dn, x, u)
        nd.calcDiff(dn, x, u)
        assert d.cost == pytest.approx(dn.cost, rel=1e-14)
        for name, rtol in (("Fx", 1e-6), ("Fu", 1e-5), ("Lx", 1e-5), ("Lu", 1e-5)):
            ours, theirs = getattr(d, name), getattr(dn, name)
            assert np.max(np.abs(ours - theirs)) <= rtol * np.max(np.abs(theirs)), name
        for name in ("Lxx", "Lxu", "Luu"):
            ours, theirs = getattr(d, name), getattr(dn, name)
            assert np.max(np.abs(ours - theirs)) <= 1e-6 * np.max(np.abs(theirs)), name


def test_feedforward_law_between_the_knots(tmp_path):
    """The feed-forward LQR's schedule played on another grid of its horizon (its spline): at
    the knots the law is the schedule's, ``f = c``, and a 10 ms plan played at 1 ms runs as
    the 1 ms plan within 1e-3 of its Err."""
    scn = dqlqr.load_scenario(_write(tmp_path, "", "feedforward = true"))
    ctrl = scn.controller()
    s = ctrl.schedule
    for k in (0, 17, 300):
        G, f = ctrl.law_at(k * TAU, None, None)
        assert np.allclose(G, s.gains(slice(k, k + 1))[0], rtol=1e-12, atol=1e-12)
        assert np.allclose(f, s.feedforward[k], rtol=1e-12, atol=1e-12)
    coarse = scn.with_overrides(step=0.01)
    played = scn.simulate(controller=scn.lqr_controller(coarse.plan()))
    fine = scn.simulate()
    assert played.meta["metrics"]["error"] == pytest.approx(fine.meta["metrics"]["error"], rel=1e-3)
