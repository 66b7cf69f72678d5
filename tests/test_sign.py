"""The one sign rule: continuity, the reference against the start, sampled rows."""

from __future__ import annotations

import numpy as np
import pytest

from dqlqr import dualquat as dq
from dqlqr import sign
from dqlqr.errors import TrajectoryError


def _unit_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(n, 4))
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    return dq.from_pose(r, rng.normal(size=(n, 3)))


def test_continuous_flips_exactly_the_rows_on_the_far_side():
    h = _unit_poses(50, 1)
    flip = np.where(np.random.default_rng(2).random(50) < 0.5, -1.0, 1.0)
    # a small rotation away from each row, then flipped: continuity must undo the flip
    nudged = h + 1e-3 * _unit_poses(50, 3)
    s = sign.continuous(nudged * flip[:, None], h)
    np.testing.assert_array_equal(s, flip)


def test_reference_sign_batched_equals_one_by_one():
    h0 = _unit_poses(20, 4)
    h_d0, dh_d0 = _unit_poses(2, 5)
    batched = sign.reference_sign(h0, h_d0, dh_d0)
    assert batched.shape == (20,)
    for i in range(20):
        assert batched[i] == sign.reference_sign(h0[i], h_d0, dh_d0)
        # the far side: h0 . h_d0 < 0 exactly when the reference is negated
        d = float(h0[i, :4] @ h_d0[:4])
        assert batched[i] == (-1.0 if d < -sign.TOLERANCE else 1.0)


def test_reference_sign_at_a_tie_follows_the_motion():
    """180 degrees away (dot 0): the side the reference moves onto decides, and a reference and
    its negation end up the same."""
    h0 = np.array([0.0, 0.0, 1.0, 0.0, 0, 0, 0, 0])
    h_d0 = np.array([1.0, 0.0, 0.0, 0.0, 0, 0, 0, 0])
    dh_d0 = np.array([0.0, 0.0, -1.0, 0.0, 0, 0, 0, 0])
    assert sign.reference_sign(h0, h_d0, dh_d0) == -1.0
    assert sign.reference_sign(h0, -h_d0, -dh_d0) == 1.0
    assert sign.reference_sign(h0, h_d0) == 1.0  # no motion given: kept


def test_continuous_rows_ignore_the_signs_of_the_file():
    rng = np.random.default_rng(6)
    q = np.cumsum(rng.normal(0, 0.05, size=(30, 4)), axis=0) + np.array([1.0, 0, 0, 0])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    flips = np.where(rng.random(30) < 0.5, -1.0, 1.0)
    a = sign.continuous_rows(q)
    b = sign.continuous_rows(q * flips[:, None])
    np.testing.assert_array_equal(a, b)
    assert np.all(np.sum(a[1:] * a[:-1], axis=1) >= 0)
    np.testing.assert_array_equal(sign.continuous_rows(q, reference=-a[0]), -a)
    with pytest.raises(TrajectoryError, match="sign_reference"):
        sign.continuous_rows(q, reference=np.ones(3))
