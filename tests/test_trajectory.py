"""Reference trajectories: the paper's formulas, exact derivatives, shapes and refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqlqr import dualquat as dq
from dqlqr.errors import InputError, TrajectoryError
from dqlqr.trajectory import (
    ConstantTrajectory,
    FunctionTrajectory,
    PaperTrajectory,
    Trajectory,
    as_times,
)

#: h(theta0) of the COMAU Smart Six at the paper's start configuration (reading notes).
H_THETA0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, -0.5375, 0.0, 0.398535])
T = np.linspace(0.0, 3.0, 3001)


def central_difference(traj: Trajectory, t: np.ndarray, dt: float = 1e-6) -> np.ndarray:
    return (traj.sample(t + dt)[0] - traj.sample(t - dt)[0]) / (2 * dt)


def test_paper_poses_are_unit_and_sign_continuous() -> None:
    h, _ = PaperTrajectory().sample(T)
    assert h.shape == (3001, 8)
    np.testing.assert_allclose(dq.norm(h), np.tile([1.0, 0.0], (3001, 1)), atol=1e-14)
    assert np.all(np.sum(h[1:, :4] * h[:-1, :4], axis=-1) > 0.99)


def test_paper_derivative_is_exact() -> None:
    # a central difference with dt = 1e-6 has truncation error ~ dt^2 |h'''| / 6 ~ 1e-11 and
    # rounding error ~ eps / dt ~ 1e-10: the analytic derivative must agree to that level.
    traj = PaperTrajectory()
    _, dh = traj.sample(T)
    assert np.abs(central_difference(traj, T) - dh).max() < 1e-8


def test_paper_start_values() -> None:
    h, _ = PaperTrajectory().sample(0.0)
    np.testing.assert_allclose(dq.translation(h), [1.09707, 0.2, 1.075], atol=1e-15)
    # r_d(0) = cos(pi/2) + sin(pi/2) v/|v|, v = (1, 0, -2)
    np.testing.assert_allclose(h[:4], np.array([0.0, 1.0, 0.0, -2.0]) / np.sqrt(5), atol=1e-15)


def test_paper_start_is_036_m_and_180_degrees_from_the_robot() -> None:
    h, _ = PaperTrajectory().sample(0.0)
    distance = np.linalg.norm(dq.translation(H_THETA0) - dq.translation(h))
    assert distance == pytest.approx(np.sqrt(0.3**2 + 0.2**2), abs=1e-12)
    assert distance == pytest.approx(0.3606, abs=1e-4)
    # relative rotation r0* r_d has scalar part 0: a half turn
    assert abs(np.dot(H_THETA0[:4], h[:4])) < 1e-15


def test_paper_translation_formula() -> None:
    h, _ = PaperTrajectory().sample(T)
    c, s = np.cos(np.pi * T), np.sin(np.pi * T)
    want = np.stack([0.99707 + 0.1 * c, 0.1 + 0.1 * c, 1.075 + 0.1 * s], -1)
    np.testing.assert_allclose(dq.translation(h), want, atol=1e-14)


def test_paper_rotation_angle_and_axis() -> None:
    h, _ = PaperTrajectory().sample(T)
    phi = 0.25 * np.sin(np.pi * T) + np.pi
    np.testing.assert_allclose(h[:, 0], np.cos(phi / 2), atol=1e-15)
    v = np.stack([np.cos(np.pi * T), np.sin(np.pi * T), np.sin(np.pi * T) - 2], -1)
    axis = v / np.linalg.norm(v, axis=-1, keepdims=True)
    np.testing.assert_allclose(h[:, 1:4], np.sin(phi / 2)[:, None] * axis, atol=1e-15)


@pytest.mark.parametrize("shape", [(), (5,), (2, 3)])
def test_shapes(shape: tuple[int, ...]) -> None:
    t = np.full(shape, 0.7)
    for traj in (PaperTrajectory(), ConstantTrajectory(dq.ONE)):
        h, dh = traj.sample(t)
        assert h.shape == shape + (8,)
        assert dh.shape == shape + (8,)


unit_quat = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=25, deadline=None)
@given(
    center=st.tuples(*[st.floats(-2, 2)] * 3),
    amplitude=st.floats(0, 0.5),
    offset=unit_quat,
)
def test_moved_paper_trajectory(
    center: tuple[float, float, float], amplitude: float, offset: tuple[float, ...]
) -> None:
    ro = np.array(offset) / np.linalg.norm(offset)
    traj = PaperTrajectory(center=center, amplitude=amplitude, orientation_offset=ro)
    t = np.linspace(-1.0, 4.0, 101)
    h, dh = traj.sample(t)
    assert dq.is_unit(h, atol=1e-12)
    assert np.abs(central_difference(traj, t) - dh).max() < 1e-8
    # translation is the paper's, scaled about the centre; rotation is left-multiplied
    c, s = np.cos(np.pi * t), np.sin(np.pi * t)
    np.testing.assert_allclose(
        dq.translation(h), np.array(center) + amplitude * np.stack([c, c, s], -1), atol=1e-12
    )
    h0, _ = PaperTrajectory().sample(t)
    np.testing.assert_allclose(h[:, :4], dq.qmul(ro, h0[:, :4]), atol=1e-14)


def test_describe_is_json() -> None:
    d = PaperTrajectory().describe()
    assert json.loads(json.dumps(d)) == d
    assert d == {
        "kind": "paper",
        "center": [0.99707, 0.1, 1.075],
        "amplitude": 0.1,
        "orientation_offset": [1.0, 0.0, 0.0, 0.0],
    }
    assert PaperTrajectory().duration is None


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"center": [1.0, 2.0]}, "center"),
        ({"center": [1.0, np.nan, 0.0]}, "center"),
        ({"amplitude": -0.1}, "amplitude"),
        ({"amplitude": np.inf}, "amplitude"),
        ({"orientation_offset": [1.0, 1.0, 0.0, 0.0]}, "unit quaternion"),
        ({"orientation_offset": [1.0, 0.0, 0.0]}, "unit quaternion"),
    ],
)
def test_paper_refuses_bad_parameters(kwargs: dict[str, object], word: str) -> None:
    with pytest.raises(TrajectoryError, match=word):
        PaperTrajectory(**kwargs)  # type: ignore[arg-type]


def test_non_finite_times_are_refused() -> None:
    with pytest.raises(TrajectoryError, match="finite"):
        PaperTrajectory().sample([0.0, np.nan])
    assert issubclass(TrajectoryError, InputError)


def test_constant_trajectory() -> None:
    h0, _ = PaperTrajectory().sample(0.3)
    h, dh = ConstantTrajectory(h0).sample(T[:10])
    np.testing.assert_array_equal(h, np.tile(h0, (10, 1)))
    np.testing.assert_array_equal(dh, 0.0)
    with pytest.raises(TrajectoryError, match="unit dual quaternion"):
        ConstantTrajectory(2 * h0)


def test_function_trajectory_and_duration() -> None:
    paper = PaperTrajectory()
    traj = FunctionTrajectory(
        lambda t: paper.sample(t)[0], lambda t: paper.sample(t)[1], name="copy", duration=2.0
    )
    np.testing.assert_array_equal(traj.sample(T[:2001])[1], paper.sample(T[:2001])[1])
    traj.check_covers(2.0)
    with pytest.raises(TrajectoryError, match=r"covers \[0, 2\] s, shorter than the horizon 3"):
        traj.check_covers(3.0)
    with pytest.raises(TrajectoryError, match="covers"):
        traj.sample(2.5)
    bad = FunctionTrajectory(lambda t: np.zeros(8), lambda t: np.zeros(8))
    with pytest.raises(TrajectoryError, match="shape"):
        bad.sample(T[:3])
    assert traj.describe() == {"kind": "function", "name": "copy", "duration": 2.0}


def test_as_times() -> None:
    np.testing.assert_array_equal(as_times([0, 1]), [0.0, 1.0])
    with pytest.raises(TrajectoryError):
        as_times([0.0, 1.5], duration=1.0)
