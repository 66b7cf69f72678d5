"""Robots: the pose and pose Jacobian against Pinocchio, finite differences and the paper."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from dqlqr import dualquat as dq
from dqlqr.errors import DqlqrError, FrameNotFound, InputError, RobotError
from dqlqr.robot import BUILTINS, Robot, load_robot, robot_from_spec

THETA0 = np.array([0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0])

# Two links: a continuous joint (stored as cos/sin, so nq = 3, nv = 2), a revolute one, a tool.
TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="tip"/>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.4 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="tool" type="fixed">
    <parent link="l2"/><child link="tip"/>
    <origin xyz="0.3 0 0.1" rpy="0.3 0.2 0.1"/>
  </joint>
</robot>
"""


@cache
def _load(name: str) -> Robot:
    return load_robot(name)


@pytest.fixture(scope="module", params=list(BUILTINS))
def robot(request: pytest.FixtureRequest) -> Robot:
    """Each built-in robot, loaded once per test run."""
    return _load(request.param)


@pytest.fixture(scope="module")
def comau() -> Robot:
    return _load("comau_smart_six")


@pytest.fixture
def two_link_urdf(tmp_path: Path) -> Path:
    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF)
    return path


def _fd_jacobian(robot: Robot, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of ``pose`` along each tangent direction, through ``integrate``."""
    J = np.zeros((8, robot.nv))
    for i in range(robot.nv):
        e = np.zeros(robot.nv)
        e[i] = eps
        J[:, i] = (robot.pose(robot.integrate(q, e)) - robot.pose(robot.integrate(q, -e))) / (
            2 * eps
        )
    return J


def _assert_continuous_path(robot: Robot, q0: np.ndarray, v: np.ndarray, steps: int) -> np.ndarray:
    """Poses along ``q0 (+) s v``, s in [0, 1]: every step is the Jacobian's to second order.

    ``h_{k+1} - h_k = J_k dv + O(|dv|^2)``; a sign jump would be off by about ``2``, which is
    four orders of magnitude above the bound with ``|dv| ~ 5e-3``.
    """
    dv = v / steps
    h, J = zip(
        *(
            robot.pose_and_jacobian(robot.integrate(q0, s * v))
            for s in np.linspace(0.0, 1.0, steps + 1)
        ),
        strict=True,
    )
    H, Js = np.array(h), np.array(J)
    residual = np.linalg.norm(np.diff(H, axis=0) - Js[:-1] @ dv, axis=1)
    k = int(np.argmax(residual))
    assert residual[k] <= 5.0 * float(dv @ dv) + 1e-12, (
        f"{robot.name}: pose jumps at step {k}: |dh - J dv| = {residual[k]:.3g}, |dv| = "
        f"{np.linalg.norm(dv):.3g}"
    )
    return H


# ------------------------------------------------------------------ the paper's arm


def test_comau_pose_at_theta0(comau: Robot) -> None:
    """notes/reading-the-paper.md: the product of DQ Robotics' link dual quaternions."""
    h = comau.pose(THETA0)
    np.testing.assert_allclose(h, [0, 0, 1, 0, 0, -0.5375, 0, 0.398535], atol=1e-9)
    M = comau.placement(THETA0)
    np.testing.assert_allclose(M.translation, [0.79707, 0.0, 1.075], atol=1e-9)
    np.testing.assert_allclose(M.rotation, np.diag([-1.0, 1.0, -1.0]), atol=1e-9)
    np.testing.assert_allclose(dq.translation(h), [0.79707, 0.0, 1.075], atol=1e-9)
    assert comau.home is not None
    np.testing.assert_array_equal(comau.home, THETA0)
    assert (comau.nq, comau.nv, comau.frame) == (6, 6, "tool")


# ------------------------------------------------------------ every built-in robot


def test_pose_jacobian_matches_finite_differences(robot: Robot) -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = robot.random_configuration(rng)
        J = robot.pose_jacobian(q)
        assert J.shape == (8, robot.nv)
        np.testing.assert_allclose(J, _fd_jacobian(robot, q), atol=1e-6, err_msg=robot.name)
        h2, J2 = robot.pose_and_jacobian(q)
        np.testing.assert_array_equal(h2, robot.pose(q))
        np.testing.assert_array_equal(J2, J)


def test_pose_matches_pinocchio_placement(robot: Robot) -> None:
    rng = np.random.default_rng(12)
    data = robot.model.createData()  # independent of the robot's own data
    for _ in range(20):
        q = robot.random_configuration(rng)
        h = robot.pose(q)
        assert h.shape == (8,)
        assert dq.is_unit(h, atol=1e-12)
        pin.framesForwardKinematics(robot.model, data, q)
        M = data.oMf[robot.frame_id]
        np.testing.assert_allclose(dq.translation(h), M.translation, atol=1e-12)
        np.testing.assert_allclose(dq.matrix_from_quat(h[:4]), M.rotation, atol=1e-12)
        assert robot.placement(q).isApprox(M, 1e-12)
        assert dq.to_se3(h).isApprox(M, 1e-12)


def test_sign_chain_is_the_rotation(robot: Robot) -> None:
    """The half-angle chain that picks the sign is +-Pinocchio's rotation, never in between.

    If it were not (a URDF read wrongly), ``h . chain`` could come near 0 and the sign would
    be a coin toss.
    """
    rng = np.random.default_rng(13)
    for _ in range(20):
        q = robot.random_configuration(rng)
        h = robot.pose(q)
        chain = robot.chain_quaternion(q)
        assert float(np.dot(h[:4], chain)) == pytest.approx(1.0, abs=1e-12)


def test_pose_is_continuous_between_two_configurations(robot: Robot) -> None:
    rng = np.random.default_rng(14)
    q0, q1 = robot.random_configuration(rng), robot.random_configuration(rng)
    v = np.asarray(pin.difference(robot.model, q0, q1))
    H = _assert_continuous_path(robot, q0, v, steps=2000)
    np.testing.assert_allclose(H[-1], robot.pose(q1), atol=1e-9)


def test_full_turn_of_a_revolute_joint_flips_the_sign(robot: Robot) -> None:
    """By design (the paper's, DQ Robotics'): ``h(q + 2 pi e_i) = -h(q)``.

    A joint's dual quaternion is ``cos(q/2) + sin(q/2) axis``, which is ``-1`` times itself a
    turn later: the same pose, continuous along the turn, but the opposite sign. ``pose`` is
    continuous in ``q``, not periodic in it.
    """
    rng = np.random.default_rng(15)
    q = robot.random_configuration(rng)
    h = robot.pose(q)
    for i in range(robot.nv):
        turn = np.zeros(robot.nv)
        turn[i] = 2 * math.pi
        np.testing.assert_allclose(robot.pose(robot.integrate(q, turn)), -h, atol=1e-9)
    turn = np.zeros(robot.nv)
    turn[0] = 2 * math.pi  # the base joint: the longest lever, the fastest-moving tool
    H = _assert_continuous_path(robot, q, turn, steps=2000)
    np.testing.assert_allclose(H[-1], -h, atol=1e-9)


def test_ur_arms_are_different() -> None:
    """ur3/ur5/ur10 are three arms (example-robot-data 5.0's ``erd.load("ur3")`` is the UR5).

    At q = 0 the UR arms are stretched out horizontally; the tool's distance from the base is
    the reach (data sheets: 500, 850, 1300 mm including the wrist's offsets).
    """
    reach = {
        n: float(np.linalg.norm(dq.translation(_load(n).pose(np.zeros(6)))))
        for n in ("ur3", "ur5", "ur10")
    }
    assert reach["ur3"] == pytest.approx(0.50, abs=0.05)
    assert reach["ur5"] == pytest.approx(0.84, abs=0.05)
    assert reach["ur10"] == pytest.approx(1.21, abs=0.05)
    assert {n: Path(str(_load(n).urdf_path)).name for n in reach} == {
        "ur3": "ur3_robot.urdf",
        "ur5": "ur5_robot.urdf",
        "ur10": "ur10_robot.urdf",
    }


def test_panda_is_the_seven_joint_arm() -> None:
    panda = _load("panda")
    assert (panda.nq, panda.nv) == (7, 7)
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert panda.frame == "panda_hand_tcp"
    xarm = _load("xarm7")
    assert (xarm.nq, xarm.nv) == (7, 7)


def test_builtins_have_meshes_for_playback(robot: Robot) -> None:
    assert robot.visual_model is not None and robot.visual_model.ngeoms > 0


# ----------------------------------------------------------------- URDF files


def test_urdf_with_a_continuous_joint(two_link_urdf: Path) -> None:
    robot = load_robot(urdf=two_link_urdf, frame="tip")
    assert (robot.nq, robot.nv) == (3, 2)  # the continuous joint is stored as (cos, sin)
    assert robot.name == "two_link"
    rng = np.random.default_rng(16)
    for _ in range(20):
        q = robot.random_configuration(rng)
        assert np.hypot(q[0], q[1]) == pytest.approx(1.0)
        h = robot.pose(q)
        assert dq.is_unit(h, atol=1e-12)
        assert dq.to_se3(h).isApprox(robot.placement(q), 1e-12)
        np.testing.assert_allclose(robot.pose_jacobian(q), _fd_jacobian(robot, q), atol=1e-6)


def test_continuous_joint_sign_wraps_at_pi(two_link_urdf: Path) -> None:
    """A continuous joint's angle is read from (cos, sin) in (-pi, pi]: the sign of ``h`` is
    continuous inside that interval and flips where the angle wraps (the module docstring).

    Unlike a revolute joint, a full turn of it returns to the same ``q`` and the same ``h``.
    """
    robot = load_robot(urdf=two_link_urdf, frame="tip")
    q = robot.integrate(robot.neutral(), [-math.pi + 0.01, 0.4])
    _assert_continuous_path(robot, q, np.array([2 * math.pi - 0.02, 0.0]), steps=2000)
    back = robot.integrate(q, [2 * math.pi, 0.0])
    np.testing.assert_allclose(back, q, atol=1e-12)
    np.testing.assert_allclose(robot.pose(back), robot.pose(q), atol=1e-9)
    # across the wrap: the same pose, the opposite sign
    before = robot.pose(robot.integrate(robot.neutral(), [math.pi - 1e-9, 0.4]))
    after = robot.pose(robot.integrate(robot.neutral(), [-math.pi + 1e-9, 0.4]))
    np.testing.assert_allclose(after, -before, atol=1e-8)
    # the revolute joint turning 2 pi flips the sign, as on every arm
    np.testing.assert_allclose(
        robot.pose(robot.integrate(q, [0.0, 2 * math.pi])), -robot.pose(q), atol=1e-9
    )


def test_load_example_robot_data_urdf_by_path() -> None:
    ur5 = _load("ur5")
    assert ur5.urdf_path is not None
    share = ur5.urdf_path.resolve().parents[
        4
    ]  # share/example-robot-data/robots/ur_description/urdf
    assert (share / "example-robot-data").is_dir()
    robot = load_robot(urdf=ur5.urdf_path, frame="tool0", package_dirs=[share])
    assert robot.visual_model is not None and robot.visual_model.ngeoms > 0  # meshes found
    assert (robot.nq, robot.nv, robot.frame) == (6, 6, "tool0")
    rng = np.random.default_rng(17)
    for _ in range(5):
        q = robot.random_configuration(rng)
        np.testing.assert_allclose(robot.pose(q), ur5.pose(q), atol=1e-12)
    # without package_dirs the folders above the file are searched
    assert load_robot(urdf=ur5.urdf_path, frame="tool0").visual_model is not None


def test_locked_joints(two_link_urdf: Path) -> None:
    robot = load_robot(urdf=two_link_urdf, frame="tip", locked_joints=["j2"])
    assert (robot.nq, robot.nv) == (2, 1)
    q = robot.integrate(robot.neutral(), [0.7])
    np.testing.assert_allclose(robot.pose_jacobian(q), _fd_jacobian(robot, q), atol=1e-6)


# ------------------------------------------------------------------- spec files


def _round_trip(robot: Robot) -> Robot:
    return robot_from_spec(json.loads(json.dumps(robot.spec())))


def test_spec_round_trip_builtin(comau: Robot) -> None:
    assert comau.spec() == {"name": "comau_smart_six", "frame": "tool"}
    again = _round_trip(comau)
    assert (again.name, again.frame) == ("comau_smart_six", "tool")
    np.testing.assert_array_equal(again.pose(THETA0), comau.pose(THETA0))


def test_spec_round_trip_builtin_with_another_frame() -> None:
    panda = load_robot("panda", frame="panda_link8")
    again = _round_trip(panda)
    assert (again.name, again.frame, again.nq) == ("panda", "panda_link8", 7)  # fingers locked
    q = panda.random_configuration(0)
    np.testing.assert_array_equal(again.pose(q), panda.pose(q))


def test_spec_round_trip_urdf(
    two_link_urdf: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(two_link_urdf.parent)
    robot = load_robot(urdf="two_link.urdf", frame="l2", locked_joints=["j2"])
    spec = robot.spec()
    assert spec["frame"] == "l2" and spec["locked_joints"] == ["j2"]
    assert Path(spec["urdf"]).is_absolute()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # a trace file read from another folder
    again = _round_trip(robot)
    assert (again.frame, again.nq, again.nv) == ("l2", 2, 1)
    q = robot.integrate(robot.neutral(), [1.1])
    np.testing.assert_array_equal(again.pose(q), robot.pose(q))


def test_spec_of_a_urdf_named_like_a_builtin(tmp_path: Path) -> None:
    """A user's ``ur5.urdf`` with a ``tool0`` frame is that file, not the built-in UR5."""
    path = tmp_path / "ur5.urdf"
    path.write_text(TWO_LINK_URDF.replace('"tip"', '"tool0"'))
    mine = load_robot(urdf=path, frame="tool0")
    assert mine.name == "ur5"
    assert mine.spec()["urdf"] == str(path.resolve())
    assert _round_trip(mine).nq == 3


# ------------------------------------------------------------------- bad input


def _raises(call: Callable[[], object], kind: type[DqlqrError], *parts: str) -> str:
    """``call`` raises ``kind`` (never a bare Pinocchio/numpy error) naming every ``part``."""
    with pytest.raises(DqlqrError) as info:
        call()
    assert isinstance(info.value, kind), repr(info.value)
    message = str(info.value)
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"
    return message


def test_missing_urdf(tmp_path: Path) -> None:
    path = tmp_path / "nope.urdf"
    _raises(lambda: load_robot(urdf=path, frame="tool0"), RobotError, str(path), "not found")
    _raises(lambda: load_robot(urdf=tmp_path, frame="tool0"), RobotError, str(tmp_path))


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        ("just some text\n", ("not a URDF", "<robot>", "not well-formed")),
        ("", ("not a URDF", "<robot>")),
        ('<?xml version="1.0"?>\n<scene><item/></scene>\n', ("not a URDF", "<robot>", "<scene>")),
        ('<?xml version="1.0"?>\n<robot name="x"><link name="a"></robot>\n', ("not well-formed",)),
        (  # well-formed XML, but a revolute joint needs <limit>
            '<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
            '<parent link="a"/><child link="b"/></joint></robot>',
            ("Pinocchio cannot parse",),
        ),
    ],
    ids=["text", "empty", "xml-without-robot", "broken-xml", "invalid-urdf"],
)
def test_not_a_urdf(tmp_path: Path, text: str, parts: tuple[str, ...]) -> None:
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    _raises(lambda: load_robot(urdf=path, frame="b"), RobotError, str(path), *parts)


def test_unknown_frame_lists_the_frames(two_link_urdf: Path) -> None:
    message = _raises(
        lambda: load_robot(urdf=two_link_urdf, frame="tipp"),
        FrameNotFound,
        "'tipp'",
        "Did you mean 'tip'?",
        "Frames that exist: base, j1, l1, j2, l2, tool, tip",
    )
    assert "universe" not in message
    _raises(
        lambda: load_robot("ur5", frame="gripper"),
        FrameNotFound,
        "'gripper'",
        "'ur5'",
        "tool0",
        "wrist_3_link",
    )


def test_unknown_robot_lists_the_builtins() -> None:
    message = _raises(lambda: load_robot("ur7"), RobotError, "'ur7'", "Built-in robots")
    for name in BUILTINS:
        assert name in message
    _raises(lambda: load_robot("pnda"), RobotError, "Did you mean 'panda'?")
    assert load_robot("UR5").name == "ur5"  # built-in names match case-insensitively


def test_load_robot_arguments() -> None:
    _raises(lambda: load_robot(), InputError, "built-in name", "urdf=")
    _raises(lambda: load_robot("ur5", urdf="x.urdf"), InputError, "either")
    _raises(lambda: load_robot(urdf="x.urdf"), InputError, "x.urdf", "frame=")


def test_unknown_locked_joint(two_link_urdf: Path) -> None:
    _raises(
        lambda: load_robot(urdf=two_link_urdf, frame="tip", locked_joints=["finger"]),
        RobotError,
        "'finger'",
        "j1",
        "j2",
    )


@pytest.mark.parametrize("method", ["pose", "pose_jacobian", "pose_and_jacobian", "placement"])
def test_bad_configuration(comau: Robot, method: str) -> None:
    call = getattr(comau, method)
    robot = "'comau_smart_six'"
    _raises(lambda: call(np.zeros(5)), InputError, "q:", "length 6", "(5,)", robot)
    _raises(lambda: call(np.zeros((1, 6))), InputError, "q:", "length 6", "(1, 6)")
    _raises(lambda: call(3.0), InputError, "q:", "length 6")
    _raises(lambda: call("zero"), InputError, "q:", "6 numbers", "'zero'")
    nan = THETA0.copy()
    nan[2] = np.nan
    _raises(lambda: call(nan), InputError, "q:", "[2]", "not finite", robot)
    inf = THETA0.copy()
    inf[[0, 5]] = [np.inf, -np.inf]
    _raises(lambda: call(inf), InputError, "q:", "[0, 5]", "not finite")


def test_bad_tangent_vector(comau: Robot) -> None:
    _raises(lambda: comau.integrate(THETA0, np.zeros(7)), InputError, "v:", "length 6")
    _raises(lambda: comau.integrate(THETA0, [np.nan] * 6), InputError, "v:", "not finite")
    _raises(lambda: comau.integrate(THETA0[:3], np.zeros(6)), InputError, "q:", "length 6")


def test_bad_configuration_with_nq_not_nv(two_link_urdf: Path) -> None:
    robot = load_robot(urdf=two_link_urdf, frame="tip")
    _raises(
        lambda: robot.pose(np.zeros(4)),
        InputError,
        "q:",
        "length 3 (or 2 joint angles)",
        "'two_link'",
    )
    # nv = 2 numbers are joint angles: the continuous joint's (cos, sin) = (1, 0)
    np.testing.assert_array_equal(robot.pose(np.zeros(2)), robot.pose(robot.neutral()))
    _raises(lambda: robot.integrate(robot.neutral(), np.zeros(3)), InputError, "v:", "length 2")


def _pose_and_jacobian_as_the_formula_reads(robot: Robot, q: np.ndarray):
    """``h`` from Pinocchio's rotation matrix (Shepperd) on the chain product's side, and
    ``J = (1/2) H8-(h) [0; Jw; 0; Jv + p x Jw]`` from the LOCAL_WORLD_ALIGNED Jacobian."""
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    J6 = pin.computeFrameJacobian(robot.model, robot.data, q, robot.frame_id, lwa)
    pin.updateFramePlacement(robot.model, robot.data, robot.frame_id)
    M = robot.data.oMf[robot.frame_id]
    r = dq.quat_from_matrix(np.asarray(M.rotation))
    if np.dot(r, robot.chain_quaternion(q)) < 0:
        r = -r
    h = dq.from_pose(r, np.asarray(M.translation))
    Jv, Jw = J6[:3], J6[3:]
    xi = np.zeros((8, robot.nv))
    xi[1:4] = Jw
    xi[5:8] = Jv + np.cross(np.asarray(M.translation), Jw, axis=0)
    return h, 0.5 * dq.hminus(h) @ xi


def test_pose_and_jacobian_equal_the_formula(robot: Robot) -> None:
    """``pose``, ``pose_jacobian`` and the batched call equal the formulas as they read (another
    route through Pinocchio: LOCAL_WORLD_ALIGNED, the frame placement, Shepperd's quaternion),
    for random configurations and small steps from them; a pure function of ``q``."""
    rng = np.random.default_rng(16)
    Q = []
    for _ in range(50):
        q = robot.random_configuration(rng)
        Q += [q, q + rng.normal(0.0, 0.02, robot.nq)]
    H, JJ = robot.pose_and_jacobian_many(np.array(Q))
    for i, qq in enumerate(Q):
        h_ref, J_ref = _pose_and_jacobian_as_the_formula_reads(robot, qq)
        h, J = robot.pose_and_jacobian(qq)
        np.testing.assert_allclose(h, h_ref, rtol=0, atol=2e-15)
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(H[i], h_ref, rtol=0, atol=2e-15)
        np.testing.assert_allclose(JJ[i], J_ref, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(robot.pose(qq), h)
        np.testing.assert_array_equal(robot.pose_jacobian(qq), J)
    # pure: the same configuration gives the same pose, whatever came before
    np.testing.assert_array_equal(robot.pose(Q[0]), robot.pose_and_jacobian(Q[0])[0])


def test_batched_pose_takes_the_side_it_is_given(robot: Robot) -> None:
    """``side_of``: each pose on the side of the given row, its Jacobian following."""
    rng = np.random.default_rng(17)
    Q = np.array([robot.random_configuration(rng) for _ in range(8)])
    H, J = robot.pose_and_jacobian_many(Q)
    flip = np.where(rng.random(8) < 0.5, -1.0, 1.0)
    H2, J2 = robot.pose_and_jacobian_many(Q, side_of=H * flip[:, None])
    np.testing.assert_array_equal(H2, H * flip[:, None])
    np.testing.assert_array_equal(J2, J * flip[:, None, None])


def test_sign_along_a_slow_full_turn(comau: Robot) -> None:
    """Stepping slowly through a full turn, each pose on the side of the previous one (as the
    closed loop does) stays on the chain product's side and ends on ``-h``, as the chain
    product does."""
    q = THETA0.copy()
    h = comau.pose(q)
    prev = h[None]
    for k in range(1, 2001):
        qk = q.copy()
        qk[0] += 2 * math.pi * k / 2000
        prev = comau.pose_and_jacobian_many(qk[None], side_of=prev)[0]
        assert float(np.dot(prev[0, :4], comau.chain_quaternion(qk))) > 0.99
    np.testing.assert_allclose(prev[0], -h, atol=1e-12)
    np.testing.assert_allclose(comau.pose(qk), -h, atol=1e-12)


def test_batched_pose_with_continuous_joints(two_link_urdf: Path) -> None:
    """Continuous joints (``(cos, sin)`` coordinates): the batched call equals the single ones."""
    robot = load_robot(urdf=two_link_urdf, frame="tip")
    rng = np.random.default_rng(18)
    Q = np.array([robot.random_configuration(rng) for _ in range(10)])
    H, J = robot.pose_and_jacobian_many(Q)
    for i, q in enumerate(Q):
        h, Jq = robot.pose_and_jacobian(q)
        np.testing.assert_allclose(H[i], h, rtol=0, atol=1e-15)
        np.testing.assert_allclose(J[i], Jq, rtol=0, atol=1e-15)


_INERTIA = '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>'
_LIMIT = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'


def _branched_urdf() -> str:
    """An arm that forks after its first joint: the tool on one branch, a joint on the other."""
    links = "".join(
        f'<link name="{n}"><inertial><mass value="1"/>{_INERTIA}</inertial></link>'
        for n in ("base", "upper", "left", "right")
    )
    joints = "".join(
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{_LIMIT}</joint>'
        for name, parent, child, xyz, rpy, axis in (
            ("shoulder", "base", "upper", "0 0 0.3", "0.1 0 0", "0 0 1"),
            ("left_elbow", "upper", "left", "0.2 0.1 0", "0 0.4 0", "0 1 0"),
            ("right_elbow", "upper", "right", "0.2 -0.1 0", "0 0 0.3", "1 0 0"),
            ("wrist", "left", "tip", "0.3 0 0.05", "0.2 0.1 -0.3", "0 0 1"),
        )
    )
    return f'<?xml version="1.0"?><robot name="branched">{links}<link name="tip"/>{joints}</robot>'


def test_batched_pose_of_a_branched_arm(tmp_path: Path) -> None:
    """A joint that does not carry the tool (another branch) has a zero column in the batched
    Jacobian too (its copies in the forest move nothing of the tool), and every row equals the
    single call, across more configurations than one Pinocchio call takes (several forests)."""
    path = tmp_path / "branched.urdf"
    path.write_text(_branched_urdf())
    robot = load_robot(urdf=path, frame="tip")
    rng = np.random.default_rng(19)
    Q = np.array([robot.random_configuration(rng) for _ in range(40)])
    H, J = robot.pose_and_jacobian_many(Q)
    off = robot.joint_names.index("right_elbow")
    assert np.all(J[:, :, off] == 0.0)
    for i, q in enumerate(Q):
        h, Jq = robot.pose_and_jacobian(q)
        np.testing.assert_allclose(H[i], h, rtol=0, atol=1e-15)
        np.testing.assert_allclose(J[i], Jq, rtol=0, atol=1e-15)
        np.testing.assert_allclose(Jq, _fd_jacobian(robot, q), rtol=0, atol=1e-8)


def test_batched_rows_do_not_depend_on_their_batch_mates(robot: Robot) -> None:
    """A configuration gives the same bits alone, first or last of a batch, in one forest or
    split over several (the closed loop's runs must not depend on what shares their batch)."""
    rng = np.random.default_rng(20)
    Q = np.array([robot.random_configuration(rng) for _ in range(70)])
    H, J = robot.pose_and_jacobian_many(Q)
    for i in (0, 31, 32, 69):
        h1, J1 = robot.pose_and_jacobian_many(Q[i : i + 1])
        np.testing.assert_array_equal(h1[0], H[i])
        np.testing.assert_array_equal(J1[0], J[i])
    h5, J5 = robot.pose_and_jacobian_many(Q[30:35])
    np.testing.assert_array_equal(h5, H[30:35])
    np.testing.assert_array_equal(J5, J[30:35])


def test_a_pickled_robot_keeps_its_kinematics_not_its_meshes() -> None:
    """Pickling (multiprocessing, joblib) leaves the geometry models out: the UR5's were 187 MB
    and 10 s; the kinematics are the same bits, and the spec loads the meshes again."""
    import pickle

    robot = load_robot("ur5")
    assert robot.visual_model is not None and int(robot.visual_model.ngeoms) > 0
    blob = pickle.dumps(robot)
    assert len(blob) < 1_000_000
    back = pickle.loads(blob)
    assert back.visual_model is None and back.collision_model is None
    assert "not pickled" in (back.visual_error or "")
    q = np.random.default_rng(5).uniform(-2.0, 2.0, (9, robot.nq))
    for qi in q:
        for a, b in zip(robot.pose_and_jacobian(qi), back.pose_and_jacobian(qi), strict=True):
            np.testing.assert_array_equal(a, b)
    for a, b in zip(robot.pose_and_jacobian_many(q), back.pose_and_jacobian_many(q), strict=True):
        np.testing.assert_array_equal(a, b)
    again = robot_from_spec(back.spec())
    assert int(again.visual_model.ngeoms) == int(robot.visual_model.ngeoms)
