"""Dual quaternion algebra: identities, round trips and known values (independent ground truth)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from dqlqr import dualquat as dq
from dqlqr.errors import DqlqrError, InputError

SETTINGS = settings(max_examples=50, deadline=None)

finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
dual_quaternions = st.lists(finite, min_size=8, max_size=8).map(np.array)
translations = st.lists(finite, min_size=3, max_size=3).map(np.array)
unit_quaternions = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)


@st.composite
def unit_dual_quaternions(draw: st.DrawFn) -> np.ndarray:
    """A pose ``r + eps (1/2) t r`` with either sign of ``r``."""
    return dq.from_pose(draw(unit_quaternions), draw(translations))


def _stack(h: list[np.ndarray]) -> np.ndarray:
    return np.stack(h)


def _assert_same_up_to_sign(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    """``a == b`` or ``a == -b`` (a matrix fixes a pose only up to the sign of ``h``)."""
    np.testing.assert_allclose(a if np.dot(a, b) >= 0 else -a, b, atol=atol)


# ------------------------------------------------------------------- the product


@SETTINGS
@given(dual_quaternions, dual_quaternions, dual_quaternions)
def test_mul_is_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    np.testing.assert_allclose(dq.mul(dq.mul(a, b), c), dq.mul(a, dq.mul(b, c)), atol=1e-11)


@SETTINGS
@given(dual_quaternions, dual_quaternions)
def test_hamilton_operators_give_the_product(a: np.ndarray, b: np.ndarray) -> None:
    ab = dq.mul(a, b)
    np.testing.assert_allclose(dq.hplus(a) @ b, ab, atol=1e-12)
    np.testing.assert_allclose(dq.hminus(b) @ a, ab, atol=1e-12)


@SETTINGS
@given(st.lists(st.tuples(dual_quaternions, dual_quaternions), min_size=1, max_size=5))
def test_hamilton_operators_batched(pairs: list[tuple[np.ndarray, np.ndarray]]) -> None:
    a = _stack([p[0] for p in pairs])
    b = _stack([p[1] for p in pairs])
    ab = dq.mul(a, b)
    assert ab.shape == a.shape
    np.testing.assert_allclose(ab, [dq.mul(x, y) for x, y in pairs], atol=0)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", dq.hplus(a), b), ab, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", dq.hminus(b), a), ab, atol=1e-12)
    # broadcasting one against many
    np.testing.assert_allclose(dq.mul(a[0], b), [dq.mul(a[0], y) for y in b], atol=0)


@SETTINGS
@given(dual_quaternions, dual_quaternions)
def test_conjugate_of_a_product(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(dq.conj(dq.mul(a, b)), dq.mul(dq.conj(b), dq.conj(a)), atol=1e-12)


@SETTINGS
@given(dual_quaternions)
def test_conjugate_is_c8(h: np.ndarray) -> None:
    np.testing.assert_array_equal(dq.conj(h), dq.C8 @ h)
    np.testing.assert_array_equal(dq.conj(np.stack([h, -h])), np.stack([h, -h]) @ dq.C8.T)


def test_hamilton_operators_known_values() -> None:
    """``H4+(q)``, ``H4-(q)`` exactly as written in notes/reading-the-paper.md."""
    q0, q1, q2, q3 = 1.0, 2.0, 3.0, 4.0
    q = np.array([q0, q1, q2, q3])
    h4p = np.array([[q0, -q1, -q2, -q3], [q1, q0, -q3, q2], [q2, q3, q0, -q1], [q3, -q2, q1, q0]])
    h4m = np.array([[q0, -q1, -q2, -q3], [q1, q0, q3, -q2], [q2, -q3, q0, q1], [q3, q2, -q1, q0]])
    np.testing.assert_array_equal(dq.hplus4(q), h4p)
    np.testing.assert_array_equal(dq.hminus4(q), h4m)
    # i j = k, j i = -k
    i, j, k = np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    np.testing.assert_array_equal(dq.qmul(i, j), k)
    np.testing.assert_array_equal(dq.qmul(j, i), -k)
    # the 8x8 blocks [[H4(P), 0], [H4(D), H4(P)]]
    d = np.array([-0.5, 0.25, 2.0, -1.0])
    h = np.concatenate([q, d])
    zero = np.zeros((4, 4))
    np.testing.assert_array_equal(dq.hplus(h), np.block([[h4p, zero], [dq.hplus4(d), h4p]]))
    np.testing.assert_array_equal(dq.hminus(h), np.block([[h4m, zero], [dq.hminus4(d), h4m]]))
    np.testing.assert_array_equal(dq.C8, np.diag([1.0, -1, -1, -1, 1, -1, -1, -1]))


# --------------------------------------------------------------- norm, normalize


@SETTINGS
@given(unit_dual_quaternions(), unit_dual_quaternions())
def test_product_of_unit_dual_quaternions_is_unit(a: np.ndarray, b: np.ndarray) -> None:
    assert dq.is_unit(a) and dq.is_unit(b)
    ab = dq.mul(a, b)
    np.testing.assert_allclose(dq.norm(ab), [1.0, 0.0], atol=1e-12)
    assert dq.is_unit(ab)
    assert dq.is_unit(np.stack([a, b, ab]))


def test_is_unit_rejects_non_unit() -> None:
    h = dq.from_pose([1.0, 0, 0, 0], [0.1, 0.2, 0.3])
    assert not dq.is_unit(2.0 * h)
    assert not dq.is_unit(h + np.array([0, 0, 0, 0, 1e-3, 0, 0, 0]))  # P . D != 0
    assert not dq.is_unit(np.stack([h, 2.0 * h]))


@SETTINGS
@given(dual_quaternions.filter(lambda h: np.linalg.norm(h[:4]) > 0.1))
def test_normalize_is_unit_and_idempotent(h: np.ndarray) -> None:
    n = dq.normalize(h)
    assert dq.is_unit(n, atol=1e-12)
    np.testing.assert_allclose(dq.normalize(n), n, atol=1e-14)
    # it divides by the dual number norm: n * ||h|| = h (dual numbers commute with everything)
    p, s = dq.norm(h)
    np.testing.assert_allclose(np.concatenate([p * n[:4], p * n[4:] + s * n[:4]]), h, atol=1e-12)


@SETTINGS
@given(unit_dual_quaternions())
def test_normalize_keeps_unit_dual_quaternions(h: np.ndarray) -> None:
    np.testing.assert_allclose(dq.normalize(h), h, atol=1e-14)


def test_normalize_zero_primary_raises() -> None:
    with pytest.raises(InputError, match="zero primary part"):
        dq.normalize(np.zeros(8))


# -------------------------------------------------------------------- log / exp


@SETTINGS
@given(unit_dual_quaternions())
def test_exp_log_round_trip(h: np.ndarray) -> None:
    for g in (h, -h):
        lg = dq.log(g)
        np.testing.assert_array_equal(lg[[0, 4]], [0.0, 0.0])  # a pure dual quaternion
        np.testing.assert_allclose(dq.exp(lg), g, atol=1e-12)
    # h and -h are the same pose but have different logarithms
    assert not np.allclose(dq.log(h), dq.log(-h))


@pytest.mark.parametrize(
    "r",
    [
        [1.0, 0.0, 0.0, 0.0],  # identity
        [-1.0, 0.0, 0.0, 0.0],  # a turn of 2 pi: no axis
        [0.0, 1.0, 0.0, 0.0],  # half turn about x
        [0.0, 0.0, 0.0, -1.0],
        [math.cos(1e-9), math.sin(1e-9), 0.0, 0.0],  # almost identity
        [-math.cos(1e-9), 0.0, math.sin(1e-9), 0.0],  # almost a turn of 2 pi
        [-math.cos(1e-13), 0.0, math.sin(1e-13), 0.0],
    ],
)
def test_exp_log_round_trip_special(r: list[float]) -> None:
    h = dq.from_pose(r, [0.3, -0.2, 1.5])
    np.testing.assert_allclose(dq.exp(dq.log(h)), h, atol=1e-12)


def test_log_known_value() -> None:
    """A rotation of phi about z with translation t: ``log h = (phi/2) k + eps t/2``."""
    phi = 1.2
    h = dq.from_pose([math.cos(phi / 2), 0, 0, math.sin(phi / 2)], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(dq.log(h), [0, 0, 0, phi / 2, 0, 0.5, 1.0, 1.5], atol=1e-15)


def test_log_exp_batched() -> None:
    rng = np.random.default_rng(3)
    r = Rotation.random(10, random_state=rng).as_quat(scalar_first=True)
    r[::2] *= -1.0
    h = dq.from_pose(r, rng.normal(size=(10, 3)))
    lg = dq.log(h.reshape(2, 5, 8))
    assert lg.shape == (2, 5, 8)
    np.testing.assert_allclose(dq.exp(lg).reshape(10, 8), h, atol=1e-12)


# --------------------------------------------------------- poses and matrices


@SETTINGS
@given(unit_quaternions, translations)
def test_translation_and_rotation_of_a_pose(r: np.ndarray, t: np.ndarray) -> None:
    h = dq.from_pose(r, t)
    np.testing.assert_allclose(dq.translation(h), t, atol=1e-12)
    np.testing.assert_array_equal(dq.rotation(h), r)
    np.testing.assert_allclose(dq.dual(h), 0.5 * dq.qmul(np.r_[0.0, t], r), atol=1e-15)


@SETTINGS
@given(unit_dual_quaternions())
def test_matrix_round_trip_and_scipy(h: np.ndarray) -> None:
    T = dq.to_matrix(h)
    r = Rotation.from_quat(h[:4], scalar_first=True)
    np.testing.assert_allclose(T[:3, :3], r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], dq.translation(h), atol=0)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    back = dq.from_matrix(T)
    assert back[0] >= 0.0  # the sign a matrix gets
    _assert_same_up_to_sign(back, h, atol=1e-11)
    np.testing.assert_allclose(dq.to_matrix(back), T, atol=1e-12)
    # scipy's quaternion of the matrix is the same rotation (up to sign)
    q_scipy = Rotation.from_matrix(T[:3, :3]).as_quat(scalar_first=True)
    assert abs(np.dot(q_scipy, back[:4])) == pytest.approx(1.0, abs=1e-12)


def test_matrix_batched() -> None:
    rng = np.random.default_rng(5)
    rot = Rotation.random(12, random_state=rng)
    T = np.tile(np.eye(4), (3, 4, 1, 1))
    T[..., :3, :3] = rot.as_matrix().reshape(3, 4, 3, 3)
    T[..., :3, 3] = rng.normal(size=(3, 4, 3))
    h = dq.from_matrix(T)
    assert h.shape == (3, 4, 8)
    np.testing.assert_allclose(dq.to_matrix(h), T, atol=1e-12)
    for idx in np.ndindex(3, 4):
        np.testing.assert_allclose(h[idx], dq.from_matrix(T[idx]), atol=0)


@SETTINGS
@given(unit_dual_quaternions())
def test_pinocchio_se3_round_trip(h: np.ndarray) -> None:
    r = Rotation.from_quat(h[:4], scalar_first=True)
    t = dq.translation(h)
    M = pin.SE3(r.as_matrix(), t)
    g = dq.from_se3(M)
    assert g[0] >= 0.0
    _assert_same_up_to_sign(g, h, atol=1e-11)
    # Pinocchio's own quaternion of M (coeffs are x, y, z, w)
    x, y, z, w = pin.Quaternion(M.rotation).coeffs()
    assert abs(np.dot([w, x, y, z], g[:4])) == pytest.approx(1.0, abs=1e-12)
    back = dq.to_se3(h)
    assert isinstance(back, pin.SE3)
    assert back.isApprox(M, 1e-12)
    np.testing.assert_allclose(back.homogeneous, dq.to_matrix(h), atol=0)


def _rotation_near_half_turn(axis: np.ndarray, delta: float) -> np.ndarray:
    return Rotation.from_rotvec((math.pi - delta) * axis / np.linalg.norm(axis)).as_matrix()


@pytest.mark.parametrize(
    ("R", "branch"),
    [
        (np.eye(3), 0),  # trace largest
        (np.diag([1.0, -1.0, -1.0]), 1),  # half turn about x: R00 largest
        (np.diag([-1.0, 1.0, -1.0]), 2),
        (np.diag([-1.0, -1.0, 1.0]), 3),
        (_rotation_near_half_turn(np.array([1.0, 0.2, -0.1]), 1e-7), 1),
        (_rotation_near_half_turn(np.array([0.1, -1.0, 0.3]), 1e-9), 2),
        (_rotation_near_half_turn(np.array([-0.2, 0.1, 1.0]), 0.0), 3),
    ],
)
def test_quat_from_matrix_shepperd_branches(R: np.ndarray, branch: int) -> None:
    """Each of Shepperd's four branches, including half turns where the trace is -1."""
    cand = [np.trace(R), R[0, 0], R[1, 1], R[2, 2]]
    assert int(np.argmax(cand)) == branch
    q = dq.quat_from_matrix(R)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    assert q[0] >= 0.0
    np.testing.assert_allclose(dq.matrix_from_quat(q), R, atol=1e-14)
    q_scipy = Rotation.from_matrix(R).as_quat(scalar_first=True)
    assert abs(np.dot(q, q_scipy)) == pytest.approx(1.0, abs=1e-14)


@SETTINGS
@given(
    st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda a: np.linalg.norm(a) > 0.1),
    st.floats(0.0, 1e-3),
)
def test_quat_from_matrix_near_half_turn(axis: list[float], delta: float) -> None:
    """Rotations within 1e-3 rad of 180 degrees (trace ~ -1): accurate, no cancellation."""
    a = np.array(axis) / np.linalg.norm(axis)
    R = _rotation_near_half_turn(a, delta)
    assert np.trace(R) == pytest.approx(-1.0, abs=1e-5)
    q = dq.quat_from_matrix(R)
    np.testing.assert_allclose(dq.matrix_from_quat(q), R, atol=1e-14)
    # the axis is recovered to full precision, which a trace-only formula cannot do
    expected = np.r_[math.cos((math.pi - delta) / 2), math.sin((math.pi - delta) / 2) * a]
    np.testing.assert_allclose(q if np.dot(q, expected) >= 0 else -q, expected, atol=1e-14)


def test_quat_from_matrix_batched_mixes_branches() -> None:
    R = np.stack(
        [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    )
    q = dq.quat_from_matrix(R.reshape(2, 2, 3, 3))
    assert q.shape == (2, 2, 4)
    np.testing.assert_allclose(q.reshape(4, 4), np.eye(4), atol=1e-15)


# ----------------------------------------------------------------------- error


@SETTINGS
@given(unit_dual_quaternions(), unit_dual_quaternions())
def test_error(h: np.ndarray, h_d: np.ndarray) -> None:
    np.testing.assert_allclose(dq.error(h, h), np.zeros(8), atol=1e-12)
    expected = np.r_[1.0, np.zeros(7)] - dq.hplus(dq.C8 @ h) @ h_d  # 1 - h* h_d
    np.testing.assert_allclose(dq.error(h, h_d), expected, atol=1e-12)
    e = dq.error(np.stack([h, h_d]), np.stack([h_d, h_d]))
    np.testing.assert_allclose(e, [expected, np.zeros(8)], atol=1e-12)


def test_error_depends_on_the_sign() -> None:
    """``h`` and ``-h`` are the same pose, but ``1 - h* h`` is 0 and ``1 - (-h)* h`` is 2."""
    h = dq.from_pose([0.0, 0.0, 1.0, 0.0], [0.79707, 0.0, 1.075])
    np.testing.assert_allclose(dq.error(-h, h), [2.0, 0, 0, 0, 0, 0, 0, 0], atol=1e-15)


# ------------------------------------------------------------------ align_sign


def test_align_sign_makes_a_sequence_continuous() -> None:
    rng = np.random.default_rng(7)
    angles = np.linspace(0.0, 6 * math.pi, 200)
    r = np.stack([np.cos(angles / 2), np.zeros(200), np.sin(angles / 2), np.zeros(200)], -1)
    h = dq.from_pose(r, np.zeros((200, 3)))
    flipped = h * rng.choice([-1.0, 1.0], size=(200, 1))
    aligned = dq.align_sign(flipped, reference=h[0])
    np.testing.assert_allclose(aligned, h, atol=0)
    np.testing.assert_allclose(dq.align_sign(flipped[0], reference=-h[0]), -h[0], atol=0)


# ------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: dq.mul(np.zeros(7), np.zeros(8)), "a"),
        (lambda: dq.mul(np.zeros(8), np.zeros((2, 4))), "b"),
        (lambda: dq.conj(np.zeros(4)), "h"),
        (lambda: dq.conj(1.0), "h"),
        (lambda: dq.hplus(np.zeros(4)), "h"),
        (lambda: dq.hminus(np.zeros((3, 9))), "h"),
        (lambda: dq.hplus4(np.zeros(8)), "q"),
        (lambda: dq.qmul(np.zeros(3), np.zeros(4)), "a"),
        (lambda: dq.norm(np.zeros(6)), "h"),
        (lambda: dq.normalize(np.zeros(5)), "h"),
        (lambda: dq.is_unit(np.zeros(3)), "h"),
        (lambda: dq.log(np.zeros(4)), "h"),
        (lambda: dq.exp(np.zeros(6)), "g"),
        (lambda: dq.error(np.zeros(8), np.zeros(4)), "b"),
        (lambda: dq.from_pose(np.zeros(3), np.zeros(3)), "rotation"),
        (lambda: dq.from_pose(np.r_[1.0, 0, 0, 0], np.zeros(4)), "translation"),
        (lambda: dq.translation(np.zeros(7)), "h"),
        (lambda: dq.to_matrix(np.zeros(4)), "h"),
        (lambda: dq.from_matrix(np.eye(3)), "T"),
        (lambda: dq.quat_from_matrix(np.eye(4)), "R"),
        (lambda: dq.quat_from_matrix(np.zeros(9)), "R"),
        (lambda: dq.matrix_from_quat(np.zeros(3)), "q"),
        (lambda: dq.to_se3(np.tile(dq.ONE, (2, 1))), "h"),
        (lambda: dq.align_sign(np.zeros((3, 4))), "h"),
    ],
)
def test_bad_shapes_raise_input_error(call: Callable[[], object], name: str) -> None:
    with pytest.raises(InputError) as info:
        call()
    assert isinstance(info.value, DqlqrError) and isinstance(info.value, ValueError)
    message = str(info.value)
    assert message.startswith(f"{name}:"), message
    assert "expected" in message or "shape" in message, message
