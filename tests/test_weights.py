"""Weights S, Q(t), R(t): parsing rules, the paper's ramp, and every refusal."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqlqr.errors import InputError, WeightsError
from dqlqr.weights import TimeMatrix, Weights, as_weight

I8 = np.eye(8)


def test_paper_ramp() -> None:
    w = Weights.paper()
    q = w.q.at([0.0, 0.5, 0.75, 1.0, 2.0])
    assert q.shape == (5, 8, 8)
    for qi, want in zip(q, [0.001, 0.001, 0.5005, 1.0, 1.0], strict=True):
        np.testing.assert_allclose(qi, want * I8, rtol=1e-15, atol=0)
    assert w.q.at(-1.0)[0, 0] == 0.001
    np.testing.assert_array_equal(w.q.at(1.0), I8)  # exact at a knot
    np.testing.assert_array_equal(w.S, np.zeros((8, 8)))
    np.testing.assert_array_equal(w.r.at(1.7), 0.001 * I8)
    np.testing.assert_array_equal(Weights.paper(r=0.1).r.at(0.0), 0.1 * I8)


def test_scenario_line_is_three_scalar_knots() -> None:
    q = as_weight([[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]], "q")
    np.testing.assert_array_equal(q.times, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(q.values[2], I8)


def test_forms() -> None:
    d = np.arange(1.0, 9.0)
    full = np.diag(d) + 0.1 * (np.ones((8, 8)) - I8)
    np.testing.assert_array_equal(as_weight(2, "q").at(0.0), 2 * I8)
    np.testing.assert_array_equal(as_weight(list(d), "q").at(0.0), np.diag(d))
    np.testing.assert_array_equal(as_weight(full.tolist(), "q").at(5.0), full)
    np.testing.assert_array_equal(as_weight(full, "q").at(5.0), full)
    knots = as_weight([[0.0, list(d)], [2.0, full.tolist()], [3.0, 1.0]], "q")
    np.testing.assert_allclose(knots.at(1.0), 0.5 * np.diag(d) + 0.5 * full, rtol=1e-15)
    np.testing.assert_array_equal(knots.at(9.0), I8)
    # a (K, 2) array is K scalar knots, also for K = 8 (an 8x8 matrix has rows of 8)
    eight = np.stack([np.arange(8.0), np.arange(8.0) + 1], -1)
    assert as_weight(eight, "q").times.size == 8
    assert as_weight(eight.tolist(), "q").times.size == 8
    tm = as_weight(1.0, "q")
    assert as_weight(tm, "q") is tm


def test_batched_at() -> None:
    q = Weights.paper().q
    assert q.at(np.zeros((2, 3))).shape == (2, 3, 8, 8)
    assert as_weight(1.0, "r").at(np.zeros(4)).shape == (4, 8, 8)


@pytest.mark.parametrize(
    "spec",
    [
        0.3,
        list(np.linspace(0.1, 0.8, 8)),
        (np.full((8, 8), 0.01) + 0.1 * I8).tolist(),
        [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]],
        [[0.2, list(np.linspace(1.0, 2.0, 8))], [0.9, 0.5]],
        [[0.0, 0.2], [1.0, (np.full((8, 8), 0.01) + 0.1 * I8).tolist()]],
    ],
)
def test_quadratic_is_the_forms_of_the_matrices_at(spec: Any) -> None:
    """``x_k' M(t_k) x_k`` by the shortcuts (one matrix, a diagonal) equals the forms of the
    matrices :meth:`TimeMatrix.at` gives, before, between, at and after the knots."""
    w = as_weight(spec, "q")
    t = np.concatenate([[-1.0, 0.0, 0.2, 0.5, 0.9, 1.0, 3.0], np.linspace(0.0, 1.2, 50)])
    x = np.random.default_rng(0).normal(size=(t.size, 8))
    want = np.array([xk @ m @ xk for xk, m in zip(x, w.at(t), strict=True)])
    np.testing.assert_allclose(w.quadratic(t, x), want, rtol=1e-14, atol=0)
    with pytest.raises(InputError, match="expected times"):
        w.quadratic(t, x[:-1])


def test_describe_round_trip() -> None:
    d = np.arange(1.0, 9.0)
    full = np.diag(d) + 0.1 * (np.ones((8, 8)) - I8)
    w = Weights(s=list(d), q=[[0.0, 0.001], [0.5, full.tolist()]], r=[[0.0, 0.1], [1.0, 0.2]])
    desc = w.describe()
    assert json.loads(json.dumps(desc)) == desc
    assert desc["s"] == list(d)
    assert desc["r"] == [[0.0, 0.1], [1.0, 0.2]]
    assert Weights(**desc) == w
    assert Weights.paper().describe() == {
        "s": 0.0,
        "q": [[0.0, 0.001], [0.5, 0.001], [1.0, 1.0]],
        "r": 0.001,
    }


spd_factor = st.lists(st.floats(-1, 1), min_size=64, max_size=64).map(
    lambda x: np.array(x).reshape(8, 8)
)


@settings(max_examples=20, deadline=None)
@given(a=spd_factor, b=spd_factor, t=st.floats(-1, 3))
def test_interpolating_spd_knots_stays_spd(a: np.ndarray, b: np.ndarray, t: float) -> None:
    # the module's claim: checking the knots suffices, as convex combinations stay SPD
    r = as_weight([[0.0, a @ a.T + 0.1 * I8], [2.0, b @ b.T + 0.1 * I8]], "r")
    r.require_positive_definite()
    assert np.linalg.eigvalsh(r.at(t))[0] > 0


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"r": 0.0}, r"^r: expected a symmetric positive definite .*smallest eigenvalue is 0"),
        ({"r": [1, 1, 1, 1, 0, 1, 1, 1]}, r"^r: expected a symmetric positive definite"),
        ({"r": [[0.0, 0.1], [1.0, -0.1]]}, r"^r: .*positive .*at the knot t = 1 s"),
        ({"r": [[0.0, 0.1], [1.0, 0.0]]}, r"^r: expected a symmetric positive definite .*t = 1 s"),
        ({"q": -1.0}, r"^q: expected a positive semi-definite .*smallest eigenvalue is -1"),
        ({"q": [[0.0, 0.001], [1.0, -0.5]]}, r"^q: .*semi-definite.*at the knot t = 1 s"),
        ({"s": -0.1}, r"^s: expected a positive semi-definite"),
        ({"q": np.nan}, r"^q: expected finite values"),
        ({"r": np.inf}, r"^r: expected finite values"),
        ({"q": [[0.0, 0.001], [0.5, np.nan]]}, r"^q: expected finite values at the knot t = 0.5"),
        ({"q": [[np.nan, 0.001], [0.5, 1.0]]}, r"^q: knot times must be finite"),
        ({"q": [[0.0, 0.001], [1.0, 1.0], [0.5, 0.1]]}, r"^q: knot times must be strictly incr"),
        ({"q": [[0.0, 0.001], [0.0, 1.0]]}, r"^q: knot times must be strictly increasing"),
        ({"r": [1.0] * 7}, r"^r: expected a number, 8 numbers .*got shape \(7,\)"),
        ({"q": np.ones((8, 7))}, r"^q: .*got shape \(8, 7\)"),
        ({"q": [[0.0, [1.0] * 3]]}, r"^q \(knot 0, t = 0.0\): .*got shape \(3,\)"),
        ({"q": "big"}, r"^q: expected a number"),
        ({"q": True}, r"^q: expected a number"),
        ({"q": [1.0, [2.0]]}, r"^q: expected a number, 8 numbers \(diagonal\), 8x8 .*knots"),
        ({"q": np.triu(np.ones((8, 8)))}, r"^q: expected a symmetric 8x8 matrix, but \|M - M\^T\|"),
        ({"s": [[0.0, 0.0], [1.0, 1.0]]}, r"^s: the terminal weight S must be constant"),
    ],
)
def test_refusals(kwargs: dict[str, object], pattern: str) -> None:
    with pytest.raises(WeightsError, match=pattern):
        Weights(**kwargs)  # type: ignore[arg-type]


def test_weights_error_is_an_input_error() -> None:
    assert issubclass(WeightsError, InputError)


def test_time_matrix_direct() -> None:
    with pytest.raises(WeightsError, match=r"shape \(2, 8, 8\)"):
        TimeMatrix([0.0, 1.0], np.zeros((3, 8, 8)), name="q")
    with pytest.raises(InputError, match="finite"):
        Weights.paper().q.at(np.nan)
    near = I8 + 1e-13 * np.triu(np.ones((8, 8)), 1)  # asymmetric in the last bits: accepted
    tm = TimeMatrix([0.0], near[None], name="q")
    np.testing.assert_array_equal(tm.values[0], tm.values[0].T)
    assert tm.is_constant
    assert not Weights.paper().q.is_constant
