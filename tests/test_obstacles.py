"""Obstacles (planes, spheres): signed distances against geometry, and ``[[obstacles]]`` parsing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import dqlqr
from dqlqr.constraints import Plane, Sphere, obstacle
from dqlqr.errors import InputError, ScenarioError
from dqlqr.scenario import load_scenario

Q0 = [0.3, -1.2, 1.4, -1.6, -1.5, 0.2]
HEAD = f'[robot]\nname = "ur5"\nq0 = {Q0}\n'


def write(folder: Path, text: str) -> Path:
    path = folder / "scenario.toml"
    path.write_text(HEAD + text)
    return path


def test_plane_distance_is_the_height_over_the_plane() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=3)
    p0 = rng.normal(size=3)
    plane = Plane(name="p", point=p0, normal=3.0 * n)
    pts = rng.normal(size=(20, 3))
    # the foot of each point on the plane, by projection: the distance is along the unit normal
    u = n / np.linalg.norm(n)
    feet = pts - ((pts - p0) @ u)[:, None] * u
    np.testing.assert_allclose((feet - p0) @ u, 0.0, atol=1e-12)
    np.testing.assert_allclose(plane.surface_distance(pts), (pts - feet) @ u, atol=1e-12)
    np.testing.assert_allclose(plane.distance(pts, 0.1), (pts - feet) @ u - 0.1, atol=1e-12)


def test_sphere_distance_and_gradient_by_finite_differences() -> None:
    ball = Sphere(name="b", center=[0.1, -0.2, 0.3], radius=0.15)
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(10, 3))
    d = ball.surface_distance(pts)
    np.testing.assert_allclose(d, [np.sqrt(np.sum((p - ball.center) ** 2)) - 0.15 for p in pts])
    g = ball.gradient(pts)
    eps = 1e-6
    fd = np.stack(
        [
            (ball.surface_distance(pts + eps * e) - ball.surface_distance(pts - eps * e))
            / (2 * eps)
            for e in np.eye(3)
        ],
        axis=1,
    )
    np.testing.assert_allclose(g, fd, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0)


@pytest.mark.parametrize(
    ("fields", "key"),
    [
        ({"normal": [0.0, 0.0, 0.0]}, "normal"),
        ({"margin": -0.1}, "margin"),
        ({"gain": 0.0}, "gain"),
        ({"frames": ("a", "b"), "radii": (0.1,)}, "radii"),
        ({"frames": ("a",), "radii": (-0.1,)}, "radii"),
    ],
)
def test_bad_plane_fields_name_the_field(fields: dict, key: str) -> None:
    with pytest.raises(InputError) as info:
        Plane(name="p", **fields)
    assert info.value.key == key


def test_unknown_kind() -> None:
    with pytest.raises(InputError, match="plane"):
        obstacle("cube", name="c")


def test_obstacles_table_parsed(tmp_path: Path) -> None:
    scn = load_scenario(
        write(
            tmp_path,
            '[[obstacles]]\nname = "table"\nkind = "plane"\npoint = [0, 0, -0.3]\n'
            "normal = [0, 0, 2]\nmargin = 0.02\ngain = 5.0\n"
            '[[obstacles]]\nkind = "sphere"\ncenter = [0.5, 0.5, 0.5]\nradius = 0.1\n'
            'frames = ["tool0", "forearm_link"]\nradii = [0.05, 0.08]\navoid = false\n',
        )
    )
    table, ball = scn.obstacles
    assert isinstance(table, Plane) and isinstance(ball, Sphere)
    assert (table.name, table.margin, table.gain, table.frames, table.radii, table.avoid) == (
        "table",
        0.02,
        5.0,
        ("tool0",),
        (0.0,),
        True,
    )
    np.testing.assert_array_equal(table.normal, [0.0, 0.0, 1.0])
    assert (ball.name, ball.frames, ball.radii, ball.avoid, ball.gain) == (
        "obstacle 2",
        ("tool0", "forearm_link"),
        (0.05, 0.08),
        False,
        10.0,
    )
    assert scn.describe()["obstacles"][1]["radius"] == 0.1


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('kind = "cube"\n', r"\[\[obstacles\]\] 'o' kind: expected one of"),
        (
            'kind = "plane"\npoint = [0, 0, 0]\nnormal = [0, 0, 0]\n',
            r"'o' normal: expected a nonzero",
        ),
        ('kind = "plane"\npoint = [0, 0, 0]\n', r"'o' normal: missing"),
        ('kind = "sphere"\ncenter = [2, 2, 2]\nradius = 0.1\nradii = [-1]\n', r"'o' radii"),
        (
            'kind = "sphere"\ncenter = [2, 2, 2]\nradius = 0.1\nframes = ["tol0"]\n',
            r"no frame 'tol0'.*tool0",
        ),
        (
            'kind = "sphere"\ncenter = [2, 2, 2]\nradius = -0.1\n',
            r"'o' radius: expected a number >= 0",
        ),
        ('kind = "sphere"\ncenter = [2, 2, 2]\nradius = 0.1\nmargin = -1\n', r"'o' margin"),
        (
            'kind = "plane"\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\nradius = 1\n',
            r"'o' radius: only used with kind = \"sphere\", \"capsule\" or \"cylinder\", this is "
            r"kind = \"plane\"",
        ),
        (
            'kind = "plane"\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\ncolour = 1\n',
            r"'o' colour: unknown key",
        ),
        (
            'kind = "plane"\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\navoid = 1\n',
            r"'o' avoid: expected true",
        ),
    ],
)
def test_bad_obstacle_keys_are_refused(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, '[[obstacles]]\nname = "o"\n' + text))


PLANE = 'kind = "plane"\npoint = [0, 0, -0.5]\nnormal = [0, 0, 1]\n'


@pytest.mark.parametrize(
    ("text", "match"),
    [
        # an unknown kind is refused as a kind, whatever keys come with it
        (
            'kind = "cone"\ncenter = [0, 0, 0]\nradius = 0.1\n',
            r"'o' kind: expected one of "
            r"\"plane\", \"sphere\", \"box\", \"capsule\", \"cylinder\", \"mesh\", got \"cone\"",
        ),
        (
            'kind = "Sphere"\ncenter = [2, 2, 2]\nradius = 0.1\nnormal = [0, 0, 1]\n',
            r"'o' normal: only used with kind = \"plane\", this is kind = \"sphere\"",
        ),
        # an empty list is no sphere (frames) and no radius (radii), never the default
        (PLANE + "frames = []\n", r"'o' frames: expected at least one frame name, got \[\]"),
        (
            PLANE + 'frames = ["wrist_3_link", "tool0"]\nradii = [0.05]\n',
            r"'o' radii: expected 2 radii >= 0 \(m\), one per frame, got 1 number$",
        ),
        (
            PLANE + 'frames = ["tool0", "wrist_3_link", "tool0"]\n',
            r"'o' frames: \"tool0\" is given twice",
        ),
        # a frame no joint moves: its distance never changes
        (
            PLANE + 'frames = ["world"]\n',
            r"'o' frames: frame 'world' of robot 'ur5' is fixed "
            r"to the base.*expected frames on the arm, e\.g\. .*tool0",
        ),
    ],
)
def test_obstacle_inputs_are_refused_by_class(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, '[[obstacles]]\nname = "o"\n' + text))


def test_two_obstacles_of_one_name_are_refused_from_files_and_python(tmp_path: Path) -> None:
    """Names tell obstacles apart in reports and sweep columns: a name twice is refused, also
    when one is the default name of another ("obstacle 2"), and from Python as from a file."""
    two = '[[obstacles]]\nname = "obstacle 2"\n' + PLANE + "[[obstacles]]\n" + PLANE
    with pytest.raises(
        ScenarioError,
        match=r"\[\[obstacles\]\] 'obstacle 2' name: two "
        r"obstacles are named 'obstacle 2'; expected a name of its own",
    ):
        load_scenario(write(tmp_path, two))
    robot = dqlqr.load_robot("ur5")
    walls = [Plane(name="w", point=[0, 0, -0.5]), Sphere(name="w", center=[2, 0, 0])]
    with pytest.raises(InputError, match="two obstacles are named 'w'") as err:
        dqlqr.simulate(
            robot,
            Q0,
            dqlqr.PaperTrajectory(),
            dqlqr.ProportionalController(1.0),
            horizon=0.01,
            step=0.001,
            obstacles=walls,
        )
    assert (err.value.key, err.value.obstacle) == ("name", "w")
    fixed = [Plane(name="floor", point=[0, 0, -0.5], frames=("base_link",))]
    with pytest.raises(InputError, match="'base_link' of robot 'ur5' is fixed") as err:
        dqlqr.simulate(
            robot,
            Q0,
            dqlqr.PaperTrajectory(),
            dqlqr.ProportionalController(1.0),
            horizon=0.01,
            step=0.001,
            obstacles=fixed,
        )
    assert err.value.key == "frames"


def test_bad_obstacle_input_exits_2_naming_the_file_field_and_expectation(
    tmp_path: Path,
) -> None:
    from cli_runner import run_cli

    write(
        tmp_path,
        '[[obstacles]]\nname = "o"\n'
        + PLANE
        + 'frames = ["shoulder_link", ""]\n'
        + '[[obstacles]]\nname = "o"\n'
        + PLANE,
    )
    code, out, err = run_cli(["simulate", "scenario.toml", "--horizon", "0.01"], tmp_path)
    assert (code, out) == (2, "")
    assert err.strip() == (
        "dqlqr: error: scenario.toml: [[obstacles]] 'o' frames: robot 'ur5' has no frame ''"
    )


def test_start_inside_the_margin_is_refused_naming_the_obstacle(tmp_path: Path) -> None:
    robot = dqlqr.load_robot("ur5")
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.array(Q0))
    z = float(data.oMf[robot.model.getFrameId("tool0")].translation[2])
    text = (
        f'[[obstacles]]\nname = "table"\nkind = "plane"\npoint = [0, 0, {z - 0.01}]\n'
        "normal = [0, 0, 1]\nmargin = 0.02\n"
    )
    with pytest.raises(
        ScenarioError, match=r"\[\[obstacles\]\] 'table'.*0.01 m from obstacle 'table'"
    ):
        load_scenario(write(tmp_path, text))
    # outside the margin, or not avoided: accepted
    load_scenario(write(tmp_path, text.replace("0.02", "0.005")))
    load_scenario(write(tmp_path, text + "avoid = false\n"))


def test_obstacles_must_be_an_array_of_tables(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"expected \[\[obstacles\]\] tables"):
        load_scenario(write(tmp_path, "[obstacles]\nkind = 1\n"))
