"""Receding-horizon DQ-LQR (dqlqr.planner.receding) and the streaming reference."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import dqlqr
from dqlqr.errors import InputError, ScenarioError, TrajectoryError
from dqlqr.planner.dynamics import error_dynamics
from dqlqr.planner.receding import RecedingHorizon, RecedingLQRController
from dqlqr.planner.solvers import plan_window
from dqlqr.streaming import StreamingReference
from dqlqr.trajectory import SampledTrajectory


@pytest.fixture(scope="module")
def short():
    return dqlqr.load_scenario("paper").with_overrides(horizon=1.0)


def _receding(scn, window, replan, solver="euler"):
    rh = RecedingHorizon(
        scn.trajectory, scn.weights, window=window, replan=replan, step=scn.step,
        horizon=scn.horizon, solver=solver,
    )  # fmt: skip
    return RecedingLQRController(rh, pinv=scn.pseudoinverse())


def test_a_window_ending_at_the_horizon_is_the_tail_of_the_full_plan(short):
    full = short.plan()
    for solver in ("euler", "rk4"):
        ref = short.with_overrides(solver=solver).plan() if solver != "euler" else full
        tail = plan_window(short.trajectory, short.weights, 0.4, 1.0, 0.001, solver)
        assert tail.n_steps == 600 and tail.meta["window"] == [0.4, 1.0]
        np.testing.assert_allclose(tail.P, ref.P[400:], rtol=0, atol=1e-9 * np.abs(ref.P).max())
        np.testing.assert_allclose(tail.xi, ref.xi[400:], rtol=0, atol=1e-9)


@pytest.mark.parametrize("window", [1.0, 5.0])
def test_window_at_least_the_horizon_reproduces_the_full_run(short, window):
    full = short.simulate()
    ctrl = _receding(short, window, 0.05)
    run = short.simulate(ctrl)
    np.testing.assert_allclose(run.u, full.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.q, full.q, rtol=0, atol=1e-9)
    assert ctrl.receding.replans == 20  # every 0.05 s of 1 s, each the full problem's tail


def test_windows_never_reach_past_the_horizon(short):
    rh = _receding(short, 0.3, 0.1).receding
    for j in range(10):
        s = rh.plan(j)
        start, end = s.meta["window"]
        assert start == pytest.approx(0.1 * j) and end == pytest.approx(min(0.1 * j + 0.3, 1.0))
    assert rh.index(0.999) == 9 and rh.index(1.0) == 9 and rh.index(0.35) == 3


def test_a_shorter_window_costs_error(short):
    errs = {
        w: short.simulate(_receding(short, w, 0.01)).meta["metrics"]["error"] for w in (0.1, 0.5)
    }
    full = short.simulate().meta["metrics"]["error"]
    # the paper's S = 0: a short window's gains have not grown yet
    assert errs[0.1] > errs[0.5] > full * 0.999


def test_the_live_law_is_the_window_spline(short):
    ctrl = _receding(short, 0.5, 0.01)
    rh = ctrl.receding
    s = rh.window_of(3)
    h_d, dh_d = short.trajectory.sample(0.035)
    G, f = ctrl.law_at(0.035, h_d, dh_d)
    np.testing.assert_allclose(G, s.gains(slice(5, 6))[0], rtol=1e-12)  # a knot: t = 0.03 + 5 ms
    np.testing.assert_allclose(f, s.feedforward[5], rtol=1e-9, atol=1e-15)


def test_bad_windows(short):
    with pytest.raises(InputError, match=r"replan: 0.2 s is longer than the window 0.1 s"):
        _receding(short, 0.1, 0.2)
    with pytest.raises(InputError, match=r"window: 0.0005 s is not a whole number of steps"):
        _receding(short, 0.0005, 0.001)
    with pytest.raises(InputError, match="solver"):
        _receding(short, 0.5, 0.01, solver="lsoda")


def _scenario(tmp_path, controller, horizon=1.0):
    p = tmp_path / "s.toml"
    p.write_text(f'[robot]\nname = "comau_smart_six"\n[time]\nhorizon = {horizon}\n' + controller)
    return p


def test_scenario_keys(tmp_path):
    scn = dqlqr.load_scenario(_scenario(tmp_path, "[controller]\nwindow = 0.5\nreplan = 0.01\n"))
    assert (scn.window, scn.replan) == (0.5, 0.01)
    ctrl = scn.controller()
    assert isinstance(ctrl, RecedingLQRController)
    assert ctrl.describe()["window"] == 0.5
    for text, message in [
        ("window = 0.0005\n", r"\[controller\] window: expected a whole number of steps"),
        ("replan = 0.01\n", r"\[controller\] replan: only used with a window"),
        ('kind = "k"\nwindow = 0.5\n', "a receding horizon is an lqr controller"),
        ('solver = "lsoda"\nwindow = 0.5\n', 'with "euler" or "rk4"'),
        ("window = 0.1\nreplan = 0.2\n", "longer than the window"),
        ("window = -1\n", r"window: expected seconds > 0"),
    ]:
        with pytest.raises(ScenarioError, match=message):
            dqlqr.load_scenario(_scenario(tmp_path, "[controller]\n" + text))


def test_simulate_and_sweep_take_the_keys(tmp_path):
    from cli_runner import run_cli

    path = _scenario(tmp_path, "[controller]\nwindow = 0.2\nreplan = 0.05\n", horizon=0.5)
    code, out, err = run_cli(["simulate", str(path), "--json"], tmp_path)
    assert code == 0, err
    scn = dqlqr.load_scenario(path)
    want = scn.simulate().meta["metrics"]["error"]
    assert json.loads(out)["metrics"]["error"] == pytest.approx(want, rel=1e-12)
    code, out, err = run_cli(
        ["sweep", str(path), "--over", "controller.window=0.1,1.0", "-o", "r.csv", "--quiet"],
        tmp_path,
    )
    assert code == 0, err
    rows = (tmp_path / "r.csv").read_text().splitlines()
    assert rows[0].startswith("run,controller.window,")
    errors = [float(r.split(",")[3]) for r in rows[1:]]
    full = dataclasses.replace(scn, window=None, replan=None).simulate().meta["metrics"]["error"]
    assert errors[1] == pytest.approx(full, rel=1e-9)  # W = horizon: the full-horizon run
    assert errors[0] > errors[1]


# ----------------------------------------------------------------------- streaming reference


def _samples(n=301, step=0.01):
    t = np.arange(n) * step
    p = np.stack([0.5 + 0.1 * np.sin(t), 0.1 * np.cos(t), 1.0 + 0.0 * t], axis=1)
    a = 0.3 * np.sin(t)
    q = np.stack([np.cos(a / 2), np.sin(a / 2), 0 * t, 0 * t], axis=1)
    return t, p, q


def test_streaming_equals_the_csv_spline_on_the_same_samples():
    t, p, q = _samples()
    stream = StreamingReference()
    for i in range(t.size):
        stream.append(t[i], p[i], -q[i] if i % 3 == 0 else q[i])  # any signs
    csv = SampledTrajectory(t, p, q)
    x = np.linspace(0.0, 3.0, 777)
    for a, b in zip(stream.sample(x), csv.sample(x), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert stream.duration == pytest.approx(3.0)


def test_streaming_refuses_what_it_does_not_have():
    t, p, q = _samples(50)
    stream = StreamingReference(keep=20)
    with pytest.raises(TrajectoryError, match="0 samples so far"):
        stream.sample(0.0)
    for i in range(50):
        stream.append(t[i], p[i], q[i])
    with pytest.raises(TrajectoryError, match=r"samples for \[0.3, 0.49\] s, asked for"):
        stream.sample(0.5)
    with pytest.raises(TrajectoryError, match="not arrived yet, or dropped"):
        stream.sample(0.1)
    with pytest.raises(TrajectoryError, match="not after the last one"):
        stream.append(0.2, p[0], q[0])


@pytest.mark.parametrize(
    ("t", "position", "orientation", "key", "match"),
    [
        (0.0, [0.5, 0.0, 1.0], [0.5, 0.5, 0.0, 0.0], "orientation", "has norm 0.707107, expected"),
        (0.0, [0.5, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0], "orientation", "has norm 0, expected"),
        (0.0, [0.5, 0.0, 1.0], [1.0, 0.0, 0.0], "orientation", "expected a unit quaternion"),
        (0.0, [0.5, 0.0, 1.0], None, "orientation", "got None"),
        (0.0, [0.5, 0.0], [1.0, 0.0, 0.0, 0.0], "position", r"expected 3 finite numbers \(m\)"),
        (0.0, ["a", 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], "position", "got \\['a', 0.0, 1.0\\]"),
        ("soon", [0.5, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], "t", "expected a time in seconds"),
        ([0.0, 1.0], [0.5, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], "t", "expected a time in seconds"),
    ],
)
def test_a_bad_sample_is_a_trajectory_error_with_its_fields(t, position, orientation, key, match):
    """Every bad sample is refused as a TrajectoryError naming the field (never numpy's bare
    ValueError, nor a zero or non-unit quaternion taken in), and the stream is left as it was."""
    stream = StreamingReference(source="hand")
    stream.append(-1.0, [0.5, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(TrajectoryError, match=match) as err:
        stream.append(t, position, orientation)
    assert type(err.value) is TrajectoryError and str(err.value).startswith("hand: sample")
    assert err.value.key == key and err.value.expected.startswith(("a ", "3 "))
    assert len(stream) == 1
    stream.append(0.0, [0.5, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0004])  # rounded: normalised
    assert np.linalg.norm(stream._q[-1]) == pytest.approx(1.0, abs=1e-15)


def test_a_receding_run_says_what_ran_in_text_and_json(tmp_path):
    """The run's solver (the one that plans its windows), its window and replanning period,
    in simulate's text and --json and in sweep's; a swept replanning period keeps the frontier's
    points apart in the text."""
    from cli_runner import run_cli

    path = _scenario(
        tmp_path, '[controller]\nsolver = "euler"\nwindow = 0.02\nreplan = 0.002\n', 0.03
    )
    code, out, err = run_cli(["simulate", str(path), "--json"], tmp_path)
    assert code == 0, err
    result = json.loads(out)
    assert (result["solver"], result["receding"]) == ("euler", {"window": 0.02, "replan": 0.002})
    code, out, err = run_cli(["simulate", str(path), "--r", "0.01"], tmp_path)
    assert code == 0, err
    assert (
        "lqr (r = 0.01, solver euler, receding horizon: window 0.02 s, replanned every "
        "0.002 s), 30 steps" in out.splitlines()[0]
    )
    code, out, err = run_cli(["simulate", str(path), "--controller", "kff", "--json"], tmp_path)
    assert (json.loads(out)["solver"], json.loads(out)["receding"]) == (None, None)
    code, out, err = run_cli(
        ["sweep", str(path), "--over", "controller.replan=0.001,0.01", "-o", "r.csv", "--quiet"],
        tmp_path,
    )
    assert code == 0, err
    lines = out.splitlines()
    assert lines[1] == "  lqr runs: receding horizon: window 0.02 s"
    points = [x.split()[:3] for x in lines[3:]]
    assert sorted(points) == [
        ["lqr", "r=0.001", "(controller.replan=0.001)"],
        ["lqr", "r=0.001", "(controller.replan=0.01)"],
    ]
    code, out, err = run_cli(
        ["sweep", str(path), "--over", "weights.r=0.1", "-o", "q.csv", "--quiet", "--json"],
        tmp_path,
    )
    assert json.loads(out)["receding"] == {"window": 0.02, "replan": 0.002}


def test_a_receding_plan_on_a_stream_fed_ahead():
    # windows planned while the samples arrive, W + 0.1 s ahead, against the whole recording
    t, p, q = _samples()
    weights = dqlqr.Weights(s=0.0, q=1.0, r=0.001)
    csv = SampledTrajectory(t, p, q)
    whole = RecedingHorizon(csv, weights, window=0.5, replan=0.1, step=0.001, horizon=2.0)
    stream = StreamingReference()
    fed = 0
    streamed = RecedingHorizon(stream, weights, window=0.5, replan=0.1, step=0.001, horizon=2.0)
    worst = 0.0
    for j in range(12):
        while fed < t.size and t[fed] <= 0.1 * j + 0.5 + 0.1:
            stream.append(t[fed], p[fed], q[fed])
            fed += 1
        a, b = streamed.plan(j), whole.plan(j)
        worst = max(worst, float(np.abs(a.xi - b.xi).max() / np.abs(b.xi).max()))
    assert worst < 1e-6  # measured 7.7e-10: the spline's end condition, 0.1 s past the window
    with pytest.raises(TrajectoryError, match="not arrived yet"):
        streamed.plan(13)  # [1.3, 1.8] s, samples up to 1.7 s


def test_the_live_law_plans_each_window_once_the_next_one_ahead(short):
    ctrl = _receding(short, 0.2, 0.05)
    rh = ctrl.receding
    h_d, dh_d = short.trajectory.sample(0.0)
    times = np.arange(0.0, 1.0, 0.004)
    laws = [ctrl.law_at(float(t), h_d, dh_d) for t in times]
    rh.window_of(19)  # the last, prefetched: waited for
    assert rh.replans == 20
    fresh = _receding(short, 0.2, 0.05)  # no prefetch: each window planned when asked
    for t, (G, f) in zip(times[::25], laws[::25], strict=True):
        j = fresh.receding.index(float(t))
        G2, f2 = fresh.receding.spline_of(j).law_at_one(float(t))
        np.testing.assert_array_equal(G, G2)
        np.testing.assert_array_equal(f, f2)


# ------------------------------------------------- the data the windows share (WindowTerms)


def test_shared_window_data_give_the_windows_plan_window_gives(short):
    """Each window from the grid points' shared data is plan_window's own (its times i step,
    plan_window's start + k step, may differ in the last bit): to 1e-13, with the same meta;
    going back and jumping ahead start the data afresh, and what is behind is dropped."""
    rh = _receding(short, 0.5, 0.001).receding
    assert rh.terms is not None
    worst = 0.0
    for j in (0, 1, 2, 37, 300, 301, 999, 10, 620, 500):
        a = rh.plan(j)
        first, last = j, min(j + 500, 1000)
        b = plan_window(short.trajectory, short.weights, first * 0.001, last * 0.001, 0.001)
        assert a.meta == b.meta and a.n_steps == b.n_steps == last - first
        np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-15)
        for x, y in ((a.P_upper, b.P_upper), (a.xi, b.xi)):
            worst = max(worst, float(np.abs(x - y).max() / max(np.abs(y).max(), 1e-300)))
        t, rows, tq = rh.terms.window(first, last)
        np.testing.assert_array_equal(t, np.arange(first, last + 1) * 0.001)
        A, c = error_dynamics(*short.trajectory.sample(t))  # the rows of tau A_a + I/2
        np.testing.assert_allclose(rows[:, :, :8], 0.001 * A + 0.5 * np.eye(8), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rows[:, :, 8], 0.001 * c, rtol=0, atol=1e-18)
        np.testing.assert_array_equal(tq, 0.001 * short.weights.q.at(t))
        lo, hi = rh.terms.held
        assert lo <= first and last <= hi <= 1000 and hi - lo <= 500 + 256, (j, lo, hi)
    assert worst < 1e-13  # measured 1.7e-15 on the paper's 3 s


def test_a_receding_run_from_the_shared_data_is_the_run_sampled_per_window(short):
    shared = _receding(short, 0.25, 0.01)
    alone = _receding(short, 0.25, 0.01)
    alone.receding.terms = None  # each window samples its own reference (plan_window)
    a, b = short.simulate(shared), short.simulate(alone)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
    assert shared.receding.replans == alone.receding.replans == 100


def test_no_shared_data_for_a_stream_or_rk4(short):
    stream = StreamingReference()
    w = dqlqr.Weights(s=0.0, q=1.0, r=0.001)
    rh = RecedingHorizon(stream, w, window=0.5, replan=0.1, step=0.001, horizon=2.0)
    assert rh.terms is None  # a stream's spline moves as samples arrive: sampled per window
    assert _receding(short, 0.5, 0.01, solver="rk4").receding.terms is None
