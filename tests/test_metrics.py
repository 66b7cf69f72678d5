"""Table I's integral norms on traces whose integrals are known in closed form."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dqlqr.metrics import metrics


def synthetic(n=2000, step=0.001):
    t = np.arange(n + 1) * step
    e = np.zeros((n + 1, 8))
    e[:, 0] = np.exp(-t)  # ||e|| = exp(-t)
    u = np.zeros((n + 1, 8))
    u[:, 5] = 3.0 * t  # ||u|| = 3 t, du/dt = 3
    u[:, 6] = -4.0 * t  # now ||u|| = 5 t, ||du/dt|| = 5
    qdot = np.tile(np.linspace(-2.0, 1.0, 6), (n + 1, 1))
    return SimpleNamespace(t=t, e=e, u=u, qdot=qdot, sigma_min=np.full(n + 1, 0.3))


def test_integrals_match_closed_forms():
    tr = synthetic()
    T, tau = 2.0, 0.001
    m = metrics(tr)
    # left Riemann sums over [0, T): error -> 1 - exp(-T), velocity -> 5 T^2 / 2, O(tau) off
    assert m["error"] == pytest.approx(1 - np.exp(-T), abs=tau)
    assert m["velocity"] == pytest.approx(2.5 * T**2, abs=5 * T * tau)
    # ||u_k - u_{k-1}|| with u_{-1} = 0: the ramp starts at 0, so only the slope counts,
    # over the N - 1 steps from u_0 to u_{N-1}: 5 (T - tau)
    assert m["command_variation"] == pytest.approx(5 * (T - tau), rel=1e-12)
    # tau sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| |: ||u|| = 5 t rises by 5 tau each step
    assert m["speed_variation"] == pytest.approx(tau * 5 * (T - tau), rel=1e-12)
    assert m["final_error"] == pytest.approx(np.exp(-T))
    assert m["peak_joint_speed"] == 2.0
    assert m["min_sigma"] == 0.3
    assert m["error_after_1_5s"] == pytest.approx(np.exp(-1.5), rel=1e-12)


def test_jump_from_rest_counts_in_command_variation_not_in_speed_variation():
    tr = synthetic()
    tr.u = np.ones_like(tr.u)  # a constant command switched on at t = 0
    assert metrics(tr)["command_variation"] == pytest.approx(np.sqrt(8.0))
    tau = float(tr.t[1] - tr.t[0])
    assert metrics(tr)["peak_command_rate"] == pytest.approx(np.sqrt(8.0) / tau)
    tr.meta = {"u_start": [1.0] * 8}  # the command before the run: no jump
    assert metrics(tr)["command_variation"] == 0.0 == metrics(tr)["peak_command_rate"]
    assert metrics(tr)["speed_variation"] == 0.0


def test_speed_variation_is_the_matlab_expression_not_a_vector_acceleration():
    """Table I's Acc.: ``sum(abs(diff(norm_u))) * tau`` over the samples k = 0..N-1, so a
    command that turns at constant speed has none, and the final sample u_N does not count."""
    n, tau = 400, 0.01
    t = np.arange(n + 1) * tau
    tr = synthetic(n, tau)
    tr.u = np.zeros((n + 1, 8))
    tr.u[:, 1], tr.u[:, 2] = 2.0 * np.cos(np.pi * t), 2.0 * np.sin(np.pi * t)  # ||u|| = 2
    tr.u[-1] = 100.0
    m = metrics(tr)
    assert m["speed_variation"] == pytest.approx(0.0, abs=1e-12)
    # the chord of a turn of pi tau rad on a circle of radius 2, N - 1 times, plus the jump to 2
    chord = 2 * 2.0 * np.sin(np.pi * tau / 2)
    assert m["command_variation"] == pytest.approx(2.0 + (n - 1) * chord, rel=1e-12)
    # a speed that oscillates: the total variation of |sin| sampled, times tau
    tr.u[:, 1], tr.u[:, 2] = np.sin(np.pi * t), 0.0
    tr.u[-1] = 100.0
    speed = np.abs(np.sin(np.pi * t[:-1]))
    assert metrics(tr)["speed_variation"] == pytest.approx(
        tau * np.abs(np.diff(speed)).sum(), rel=1e-12
    )
    # the grid hits every peak and zero of |sin(pi t)|: four humps up and down over [0, 3.99]
    # s, the last cut at t = 3.99: a total variation of 8 - sin(0.01 pi)
    assert metrics(tr)["speed_variation"] == pytest.approx(
        tau * (8 - np.sin(np.pi * 0.01)), rel=1e-9
    )


def test_short_runs_have_no_late_error():
    tr = synthetic(n=100)
    assert "error_after_1_5s" not in metrics(tr)


def random_trace(n: int = 47, step: float = 0.03, seed: int = 5) -> SimpleNamespace:
    """A trace of random samples (no closed form to hide a summation range in)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) * step
    tr = SimpleNamespace(
        t=t,
        e=rng.normal(size=(n + 1, 8)),
        u=rng.normal(size=(n + 1, 8)),
        qdot=rng.normal(size=(n + 1, 6)),
        sigma_min=rng.uniform(0.1, 1.0, n + 1),
        meta={},
    )
    for name in ("e", "u", "qdot"):  # the final sample, in no sum but the final error: huge
        getattr(tr, name)[-1] *= 1e3
    return tr


def norm(v) -> float:
    return sum(float(x) ** 2 for x in v) ** 0.5


def test_each_metric_is_its_formula_over_its_summation_range():
    """Every metric against its definition written out here, sample by sample, on random data:
    a sum over one sample more or less (``k = 0..N`` instead of ``0..N-1``, ``1..N-1`` instead
    of ``0..N-1``) changes it by a whole random term, far beyond these tolerances."""
    tr = random_trace()
    n, tau = len(tr.t) - 1, float(tr.t[1] - tr.t[0])
    e, u, qdot = tr.e, tr.u, tr.qdot
    want = {
        # Err. = tau sum_{k=0}^{N-1} ||e_k||
        "error": tau * sum(norm(e[k]) for k in range(n)),
        # Vel. = tau sum_{k=0}^{N-1} ||u_k||
        "velocity": tau * sum(norm(u[k]) for k in range(n)),
        # Acc. = tau sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| | (sum(abs(diff(norm_u))) tau)
        "speed_variation": tau * sum(abs(norm(u[k]) - norm(u[k - 1])) for k in range(1, n)),
        # sum_{k=0}^{N-1} ||u_k - u_{k-1}||, u_{-1} = 0
        "command_variation": norm(u[0]) + sum(norm(u[k] - u[k - 1]) for k in range(1, n)),
        # max_{k=0}^{N-1} ||u_k - u_{k-1}|| / tau, u_{-1} = 0
        "peak_command_rate": max([norm(u[0])] + [norm(u[k] - u[k - 1]) for k in range(1, n)]) / tau,
        "final_error": norm(e[n]),
        "peak_joint_speed": max(abs(float(x)) for k in range(n) for x in qdot[k]),
        "min_sigma": min(float(s) for s in tr.sigma_min),
    }
    got = metrics(tr)
    assert set(got) == set(want)  # 1.41 s: no late error
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-13), key
    # the late error: max ||e_k|| over t_k >= 1.5 s, on a run that long
    long = random_trace(n=80, step=0.025)
    long.e[60] *= 1e4  # t_60 = 1.5 s counts; t_59 does not
    long.e[59] *= 1e5
    late = max(norm(long.e[k]) for k in range(81) if long.t[k] >= 1.5 - 1e-12)
    assert late == norm(long.e[60])
    assert metrics(long)["error_after_1_5s"] == pytest.approx(late, rel=1e-15)


def test_each_dynamic_metric_is_its_formula_over_its_summation_range():
    """The dynamic plant's metrics from their records, by their definitions written out here:
    integrals over the periods ``k = 0..N-1`` (the last sample, ``k = N``, starts no period)."""
    from dqlqr.metrics import dynamic_metrics

    rng = np.random.default_rng(9)
    n, tau = 41, 0.02
    t = np.arange(n + 1) * tau
    records = {
        "tau": rng.normal(size=(n + 1, 6)) * 30,
        "qddot": rng.normal(size=(n + 1, 6)),
        "tau_peak": rng.uniform(0, 40, size=(n + 1, 6)),
        "tau_variation": rng.uniform(0, 5, size=n + 1),
        "saturated": rng.random(n + 1) < 0.3,
    }
    effort = rng.uniform(20, 60, 6)
    want = {
        "torque": tau * sum(norm(records["tau"][k]) for k in range(n)),
        "saturated_fraction": sum(bool(records["saturated"][k]) for k in range(n)) / n,
        "torque_variation": sum(float(records["tau_variation"][k]) for k in range(n)),
        "joint_acceleration": tau * sum(norm(records["qddot"][k]) for k in range(n)),
        "peak_joint_acceleration": max(
            abs(float(x)) for k in range(n) for x in records["qddot"][k]
        ),
        "peak_torque_ratio": max(
            float(records["tau_peak"][k][i]) / effort[i] for k in range(n) for i in range(6)
        ),
    }
    got = dynamic_metrics(t, records, effort)
    assert set(got) == set(want)
    for key, value in want.items():
        assert got[key] == pytest.approx(value, rel=1e-13), key
    # the last sample is not a period's: records that differ there only give the same metrics
    for name in records:
        records[name][-1] = records[name][-1] * 0 + 1e6
    assert dynamic_metrics(t, records, effort) == pytest.approx(got, rel=1e-15)
