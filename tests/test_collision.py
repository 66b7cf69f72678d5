"""Self-collision and shape obstacles (dqlqr.constraints.collision), judged from outside: coal's
distances recomputed directly from the trace's ``q``, MuJoCo's contacts and ``mj_geomDistance``
on the same hulls, finite differences, the run without ``[collisions]``."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dqlqr
from cli_runner import run_cli
from collision_reference import FOLDS, folding_reference
from dqlqr.constraints.collision import ArmGeometry, CollisionWarning
from dqlqr.constraints.obstacles import Box, Mesh, SelfCollision, check_start
from dqlqr.constraints.rows import ObstacleRows
from dqlqr.errors import InputError
from dqlqr.limits import JointLimits

MARGIN = 0.01
#: The controller step of these runs (s) and the tracking gain: the fold takes 1 s.
STEP = 0.005
K = 20.0


@pytest.fixture(scope="module")
def arms() -> dict[str, tuple[object, ArmGeometry]]:
    """The Panda and the UR5 with their collision models (hulls built once here)."""
    out = {}
    for name in ("panda", "ur5"):
        robot = dqlqr.load_robot(name)
        out[name] = (robot, ArmGeometry(robot))
    return out


def coal_min(arm: ArmGeometry, Q: np.ndarray) -> float:
    """The smallest distance over every self-collision pair along ``Q``, by coal directly."""
    return float(min(min(arm.pair_distances(q)) for q in Q))


def run(robot, trajectory, obstacles, plant=None, limits=True):
    lim = JointLimits.from_robot(robot) if limits else None
    return dqlqr.simulate(
        robot,
        robot.home,
        trajectory,
        dqlqr.FeedforwardController(K),
        horizon=trajectory.duration,
        step=STEP,
        obstacles=obstacles,
        plant=plant,
        limits=lim,
    )


def mujoco_plant(obstacles):
    from dqlqr.loop.mujoco import MujocoPlant

    return MujocoPlant(step=0.0005, obstacles=obstacles)


# ---------------------------------------------------------------------- the model and rows


def test_pairs_are_the_srdf_filtered_ones(arms) -> None:
    # ecosystem notes: the UR5 keeps 17 of its pairs after ur5.srdf, the Panda 44
    for name, n in (("ur5", 17), ("panda", 44)):
        robot, arm = arms[name]
        assert arm.srdf is not None and arm.srdf.name == f"{name}.srdf"
        assert len(arm.pairs) == n
        # Pinocchio's own SRDF filter over the same geometries gives the same link pairs
        import pinocchio as pin

        gm = robot.collision_model.copy()
        gm.addAllCollisionPairs()
        pin.removeCollisionPairs(robot.model, gm, str(arm.srdf))
        link = {g.name: robot.model.frames[g.parentFrame].name for g in gm.geometryObjects}
        theirs = {
            frozenset(
                (link[gm.geometryObjects[p.first].name], link[gm.geometryObjects[p.second].name])
            )
            for p in gm.collisionPairs
            if gm.geometryObjects[p.first].parentJoint != gm.geometryObjects[p.second].parentJoint
        }
        ours = {frozenset((arm.objects[a][1], arm.objects[b][1])) for a, b in arm.pairs}
        assert ours == theirs


def test_no_srdf_leaves_out_adjacent_and_touching_pairs_with_a_warning() -> None:
    robot = dqlqr.load_robot("ur10")  # example-robot-data ships no SRDF for it
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        arm = ArmGeometry(robot)
    assert arm.srdf is None
    model = robot.model
    for a, b in arm.pairs:
        ja, jb = arm.objects[a][2], arm.objects[b][2]
        assert ja != jb and model.parents[ja] != jb and model.parents[jb] != ja
    # every pair kept is apart at home; the ones left out touch there and are named
    assert min(arm.pair_distances(np.asarray(robot.home))) > 0.0
    (named,) = [str(w.message) for w in caught if issubclass(w.category, CollisionWarning)]
    assert "no SRDF" in named
    for a, b in arm.left_out:
        assert f"{a}/{b}" in named
    # a left-out pair touches at home, by coal directly
    link = {o[1]: i for i, o in enumerate(arm.objects)}
    for a, b in arm.left_out:
        assert min(arm.pair_distances(np.asarray(robot.home), [(link[a], link[b])])) <= 0.0


def test_rows_are_the_distance_derivative(arms) -> None:
    """-A v is d's directional derivative, by central differences of coal's distances."""
    robot, arm = arms["panda"]
    rows = ObstacleRows(robot, (SelfCollision(name="self", margin=MARGIN, arm_model=arm),))
    rng = np.random.default_rng(3)
    A, c = np.zeros((rows.n_rows, robot.nv)), np.zeros(rows.n_rows)
    checked = 0
    for _ in range(15):
        q = np.asarray(robot.home) + 0.5 * rng.standard_normal(robot.nv)
        d = rows.rows_into(q, A, c)
        v, h = rng.standard_normal(robot.nv), 1e-5
        fd = (
            np.array(rows.distances(q + h * v, exact=True)) - rows.distances(q - h * v, exact=True)
        ) / (2 * h)
        for r, j in enumerate(rows.avoided.tolist()):
            assert c[r] == pytest.approx(10.0 * (d[j] - MARGIN))
            if A[r].any():  # coal's witness points' row
                if d[j] > 1e-3:
                    assert -A[r] @ v == pytest.approx(fd[j], abs=1e-6)
                    checked += 1
            else:  # the broad phase put it beyond detection: a row that holds
                assert d[j] >= 0.05 and c[r] > 0
    assert checked > 5


def test_broad_phase_bounds_from_below_and_skips_pairs(arms) -> None:
    robot, arm = arms["panda"]
    rows = ObstacleRows(robot, (SelfCollision(name="self", margin=MARGIN, arm_model=arm),))
    rng = np.random.default_rng(4)
    skipped = 0
    for _ in range(20):
        q = np.asarray(robot.home) + 0.8 * rng.standard_normal(robot.nv)
        lower, exact = np.array(rows.distances(q)), np.array(arm.pair_distances(q))
        assert np.all(lower <= exact + 1e-9)
        near = exact < 0.05
        np.testing.assert_allclose(lower[near], exact[near], atol=1e-9)  # coal's there
        skipped += int(np.count_nonzero(lower >= 0.05))
    assert skipped > 0


def test_coal_matches_mujoco_geom_distance_on_the_same_hulls(arms) -> None:
    import mujoco

    from dqlqr.loop.mujoco import build_model

    for name in ("ur5", "panda"):
        robot, arm = arms[name]
        sc = SelfCollision(name="self", margin=MARGIN, arm_model=arm)
        model = build_model(robot, step=1e-3, obstacles=(sc,))
        data = mujoco.MjData(model)
        geoms: dict[str, list[int]] = {}
        for g in range(model.ngeom):
            body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
            geoms.setdefault(body, []).append(g)
        links = sorted({(arm.objects[a][1], arm.objects[b][1]) for a, b in arm.pairs})
        rng = np.random.default_rng(5)
        lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
        fromto, compared, worst = np.zeros(6), 0, 0.0
        for _ in range(100):
            q = rng.uniform(np.maximum(lo, -3.0), np.minimum(hi, 3.0))
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            d = arm.pair_distances(q)
            for la, lb in links:
                ours = min(
                    x
                    for (a, b), x in zip(arm.pairs, d, strict=True)
                    if {arm.objects[a][1], arm.objects[b][1]} == {la, lb}
                )
                theirs = min(
                    mujoco.mj_geomDistance(model, data, ga, gb, 1.0, fromto)
                    for ga in geoms[la]
                    for gb in geoms[lb]
                )
                if 0 < ours < 0.9 and theirs > 0:
                    compared += 1
                    worst = max(worst, abs(ours - theirs))
        assert compared > 1000
        assert worst < 1e-4


# ---------------------------------------------------------------------- runs


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_self_collision_avoided_on_the_kinematic_and_mujoco_plants(arms, name) -> None:
    robot, arm = arms[name]
    ref = folding_reference(robot)
    sc = SelfCollision(name="self-collision", margin=MARGIN, arm_model=arm)
    free = run(robot, ref, (), mujoco_plant((sc,)))
    # the unconstrained run folds the arm into itself: coal and MuJoCo both see it
    assert coal_min(arm, free.q) < 0.0
    assert free.meta["plant"]["contacts"]["count"] > 0
    for plant in (None, mujoco_plant((sc,))):
        kept = run(robot, ref, (sc,), plant)
        # the discrete-time bound: d_(k+1) - margin >= (1 - eta tau)(d_k - margin) - O(tau^2)
        assert coal_min(arm, kept.q) >= MARGIN - 1e-3
        report = kept.meta["constraints"]["collisions"]
        assert report["pairs"] == len(arm.pairs) and report["active_steps"] > 0
        assert report["min_distance"] >= MARGIN - 1e-3
        assert np.all(np.isfinite(kept.q))
        if plant is not None:
            assert kept.meta["plant"]["contacts"]["count"] == 0


def _sweep_reference(robot):
    """The UR5's shoulder pan through +1 rad: its wrist sweeps through the box put there."""
    return folding_reference(robot, fold=(1.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def _in_the_way(robot) -> np.ndarray:
    q = np.asarray(robot.home) + 0.6 * np.array([1.0, 0, 0, 0, 0, 0])
    return np.asarray(dqlqr.dualquat.translation(robot.pose(q)))


def _cube_obj(path: Path, half: float) -> Path:
    v = [(x, y, z) for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    lines = [f"v {x} {y} {z}" for x, y, z in v]
    lines += [f"f {a} {b} {c}\nf {a} {c} {d}" for a, b, c, d in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("kind", ["box", "mesh"])
def test_shape_obstacle_avoided_by_the_arm_geometry(arms, kind, tmp_path) -> None:
    robot, arm = arms["ur5"]
    centre = _in_the_way(robot) + np.array([0.0, 0.0, 0.1])
    if kind == "box":
        shape = Box(
            name="box",
            center=centre,
            size=[0.1, 0.1, 0.1],
            margin=MARGIN,
            arm="collision",
            arm_model=arm,
            orientation=[0.0, 0.0, 0.3],
        )
    else:
        shape = Mesh(
            name="mesh",
            path=str(_cube_obj(tmp_path / "cube.obj", 0.05)),
            center=centre,
            margin=MARGIN,
            arm="collision",
            arm_model=arm,
            orientation=[0.0, 0.0, 0.3],
        )
    ref = _sweep_reference(robot)

    def shape_min(Q):
        rows = ObstacleRows(robot, (shape,))
        return float(min(min(rows.distances(q, exact=True)) for q in Q))

    free = run(robot, ref, (), mujoco_plant((shape,)))
    assert shape_min(free.q) < 0.0
    assert free.meta["plant"]["contacts"]["count"] > 0
    for plant in (None, mujoco_plant((shape,))):
        kept = run(robot, ref, (shape,), plant)
        assert shape_min(kept.q) >= MARGIN - 1e-3
        (obs,) = kept.meta["constraints"]["obstacles"]
        assert obs["min_distance"] >= MARGIN - 1e-3 and obs["kind"] == kind
        if plant is not None:
            assert kept.meta["plant"]["contacts"]["count"] == 0


def test_far_from_every_pair_the_run_is_the_run_without_collisions(arms) -> None:
    robot, arm = arms["panda"]
    ref = folding_reference(robot, fold=(0.3, 0.0, 0.2, 0.0, 0.3, 0.0, 0.3))
    sc = SelfCollision(name="self-collision", margin=MARGIN, detection=0.02, arm_model=arm)
    kept = run(robot, ref, (sc,), limits=False)
    assert coal_min(arm, kept.q) > 0.02  # every pair beyond detection, all the way
    free = run(robot, ref, (), limits=False)
    assert np.array_equal(kept.q, free.q) and np.array_equal(kept.qdot, free.qdot)
    # and with the QP solved for the velocity limits: the pairs' rows (0 <= c) change no bit
    slow = JointLimits.from_robot(robot, velocity_scale=0.1)
    runs = [
        dqlqr.simulate(
            robot,
            robot.home,
            ref,
            dqlqr.FeedforwardController(K),
            horizon=ref.duration,
            step=STEP,
            obstacles=o,
            limits=slow,
        )
        for o in ((sc,), ())
    ]
    assert runs[1].meta["constraints"]["active_steps"] > 100
    assert np.array_equal(runs[0].q, runs[1].q) and np.array_equal(runs[0].qdot, runs[1].qdot)


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    name=st.sampled_from(["panda", "ur5"]),
    seed=st.integers(0, 2**16),
    scale=st.floats(0.8, 1.3),
)
def test_property_no_pair_below_the_bound(arms, name, seed, scale) -> None:
    robot, arm = arms[name]
    rng = np.random.default_rng(seed)
    fold = scale * np.asarray(FOLDS[name]) + 0.2 * rng.standard_normal(robot.nv)
    start = np.asarray(robot.home) + 0.1 * rng.standard_normal(robot.nv)
    sc = SelfCollision(name="self-collision", margin=MARGIN, arm_model=arm)
    if min(arm.pair_distances(start)) < MARGIN:
        return  # a start inside the margin is refused (test_start_inside_the_margin...)
    lim = JointLimits.from_robot(robot)
    ref = folding_reference(robot, fold=fold, duration=0.5, n=21)
    trace = dqlqr.simulate(
        robot,
        start,
        ref,
        dqlqr.FeedforwardController(K),
        horizon=0.75,
        step=STEP,
        obstacles=(sc,),
        limits=lim,
    )
    assert np.all(np.isfinite(trace.q)) and np.all(np.isfinite(trace.qdot))
    assert coal_min(arm, trace.q) >= MARGIN - 1e-3
    assert np.all(trace.q >= lim.lower) and np.all(trace.q <= lim.upper)


# ---------------------------------------------------------------------- bad input

HEAD = '[robot]\nname = "ur5"\n[time]\nhorizon = 0.02\nstep = 0.01\n'


@pytest.mark.parametrize(
    ("text", "key", "says"),
    [
        ('[collisions]\nsrdf = "nowhere.srdf"\n', "[collisions] srdf", "no such SRDF"),
        ('[collisions]\nsrdf = "bad.srdf"\n', "[collisions] srdf", "not_a_link"),
        ("[collisions]\nmargin = 0.05\n", "[collisions] margin", "wrist_2_link/ee_link"),
        (
            "[collisions]\nmargin = 0.01\ndetection = 0.005\n",
            "[collisions] detection",
            ">= the margin",
        ),
        (
            '[collisions]\n[[obstacles]]\nkind = "mesh"\npath = "junk.stl"\n'
            "center = [1.0, 1.0, 1.0]\n",
            "[[obstacles]] 'obstacle 1' path",
            "cannot load",
        ),
    ],
)
def test_bad_collision_input_exits_2_naming_the_key(tmp_path, text, key, says) -> None:
    (tmp_path / "bad.srdf").write_text(
        '<robot name="ur5"><disable_collisions link1="base_link" link2="not_a_link" '
        'reason="Never"/></robot>'
    )
    (tmp_path / "junk.stl").write_bytes(b"this is not a mesh\x00\x01")
    (tmp_path / "s.toml").write_text(HEAD + text)
    code, out, err = run_cli(["simulate", "s.toml", "--json"], tmp_path)
    assert code == 2, (out, err)
    assert key in err and says in err


def test_start_inside_the_margin_names_the_pair(arms) -> None:
    robot, arm = arms["ur5"]
    sc = SelfCollision(name="self-collision", margin=0.03, arm_model=arm)
    with pytest.raises(InputError, match="wrist_2_link/ee_link") as info:
        check_start(robot, robot.home, (sc,))
    assert info.value.pair == "wrist_2_link/ee_link" and info.value.value == pytest.approx(
        0.0198, abs=1e-4
    )


def test_simulate_json_reports_the_collisions(tmp_path) -> None:
    (tmp_path / "s.toml").write_text(
        HEAD.replace("0.02", "0.05")
        + '[collisions]\nmargin = 0.01\n[[obstacles]]\nname = "crate"\nkind = "box"\n'
        "center = [0.6, 0.6, 0.2]\nsize = [0.1, 0.1, 0.1]\n"
    )
    import json

    code, out, err = run_cli(["simulate", "s.toml", "--json"], tmp_path)
    assert code == 0, err
    report = json.loads(out)
    col = report["collisions"]
    assert col["pairs"] == 17 and col["min_distance"] == pytest.approx(0.0198, abs=1e-4)
    assert col["closest_pair"] == "wrist_2_link/ee_link"
    crate = next(o for o in report["constraints"]["obstacles"] if o["name"] == "crate")
    robot = dqlqr.load_robot("ur5")
    box = Box(name="crate", center=[0.6, 0.6, 0.2], size=[0.1, 0.1, 0.1], arm="collision")
    assert crate["min_distance"] == pytest.approx(box.closest(robot, robot.home)[0], abs=1e-3)


class _Window:
    """meshcat's window, recording the commands a scene sends (no server)."""

    def __init__(self) -> None:
        self.commands: list[dict] = []

    def send(self, command) -> None:
        self.commands.append(command.lower())


def test_playback_draws_the_shapes_and_the_hulls(arms, tmp_path) -> None:
    import meshcat

    from dqlqr.constraints.obstacles import Capsule
    from dqlqr.viz import playback

    robot, arm = arms["ur5"]
    far = dict(margin=MARGIN, arm="collision", arm_model=arm)
    cube = _cube_obj(tmp_path / "c.obj", 0.05)
    obstacles = (
        Box(name="crate", center=[1.5, 0.0, 0.2], size=[0.1, 0.2, 0.3], **far),
        Capsule(
            name="pole", center=[0.0, 1.5, 0.2], axis=[0, 0, 1], radius=0.05, length=0.3, **far
        ),
        Mesh(name="cube", path=str(cube), center=[-1.5, 0, 0.2], orientation=[0, 0, 0.5], **far),
    )
    ref = folding_reference(robot, fold=(0.1, 0, 0, 0, 0, 0), duration=0.05, n=6)
    trace = dqlqr.simulate(
        robot,
        robot.home,
        ref,
        dqlqr.FeedforwardController(K),
        horizon=ref.duration,
        step=0.025,
        obstacles=obstacles,
    )
    window = _Window()
    playback.build_scene(meshcat.Visualizer(window=window), robot, trace, hulls=True)
    objects = {c["path"]: c["object"] for c in window.commands if c["type"] == "set_object"}
    transforms = {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in window.commands
        if c["type"] == "set_transform"
    }
    node = f"/meshcat/{playback.OBSTACLES_NODE}"
    crate = objects[f"{node}/crate"]["geometries"][0]
    assert crate["type"] == "BoxGeometry"
    assert [crate["width"], crate["height"], crate["depth"]] == pytest.approx([0.1, 0.2, 0.3])
    np.testing.assert_allclose(transforms[f"{node}/crate"][:3, 3], [1.5, 0.0, 0.2])
    # the capsule's cylinder (meshcat's along y) turned onto the shape's axis z
    assert objects[f"{node}/pole/body"]["geometries"][0]["type"] == "CylinderGeometry"
    np.testing.assert_allclose(transforms[f"{node}/pole/body"][:3, 1], [0, 0, 1], atol=1e-12)
    assert f"{node}/pole/cap_a" in objects and f"{node}/cube" in objects
    R = transforms[f"{node}/cube"][:3, :3]
    np.testing.assert_allclose(R, obstacles[2].rotation_matrix, atol=1e-12)
    # every geometry of the arm's collision model, its hull's vertices as coal has them
    hulls = {p: o for p, o in objects.items() if p.startswith(f"/meshcat/{playback.HULLS_NODE}/")}
    assert len(hulls) == len(arm.objects)


def test_sweep_gets_the_collision_columns(tmp_path) -> None:
    import csv

    (tmp_path / "s.toml").write_text(
        HEAD + '[controller]\nkind = "k"\n[collisions]\nmargin = 0.01\n'
    )
    code, _, err = run_cli(
        ["sweep", "s.toml", "--over", "controller.k=5,10", "-o", "s.csv", "--quiet"], tmp_path
    )
    assert code == 0, err
    rows = list(csv.DictReader((tmp_path / "s.csv").open()))
    assert len(rows) == 2
    for row in rows:
        # the UR5's wrist_2/ee pair never moves: 0.0198 m whatever the gain
        assert float(row["collisions.min_distance"]) == pytest.approx(0.0198, abs=1e-4)
        assert float(row["min_distance[self-collision]"]) == pytest.approx(0.0198, abs=1e-4)


def test_shapes_against_frame_spheres_are_the_analytic_distances(arms) -> None:
    """arm = "frames": coal's distance from a box, a capsule and a cylinder to the tool
    frame's sphere is the closed-form one (a point to a box, to a segment, to a disc's rim)."""
    from dqlqr.constraints.obstacles import Capsule, Cylinder, frame_points

    robot, _ = arms["ur5"]
    r = 0.02
    spheres = dict(frames=("tool0",), radii=(r,), arm="frames")
    c, R = np.array([0.3, 0.2, 0.1]), np.eye(3)
    box = Box(name="box", center=c, size=[0.2, 0.1, 0.3], **spheres)
    cap = Capsule(name="cap", center=c, axis=[0, 0, 1], radius=0.05, length=0.2, **spheres)
    cyl = Cylinder(name="cyl", center=c, axis=[0, 0, 1], radius=0.05, length=0.2, **spheres)
    rng = np.random.default_rng(6)
    for _ in range(10):
        q = np.asarray(robot.home) + 0.6 * rng.standard_normal(robot.nv)
        p = frame_points(robot, q, ("tool0",))[0] - c
        box_d = np.linalg.norm(np.maximum(np.abs(R.T @ p) - [0.1, 0.05, 0.15], 0.0))
        seg = np.array([0, 0, np.clip(p[2], -0.1, 0.1)])
        cap_d = np.linalg.norm(p - seg) - 0.05
        radial = max(np.hypot(p[0], p[1]) - 0.05, 0.0)
        cyl_d = np.hypot(radial, max(abs(p[2]) - 0.1, 0.0))
        for shape, want in ((box, box_d), (cap, cap_d), (cyl, cyl_d)):
            if want > 1e-3:  # outside: coal's distance is the Euclidean one
                (d,) = ObstacleRows(robot, (shape,)).distances(q, exact=True)
                assert d == pytest.approx(want - r, abs=1e-7), shape.kind


def test_plot_draws_the_closest_pair_against_the_margin(arms) -> None:
    from dqlqr.viz import figures

    robot, arm = arms["ur5"]
    sc = SelfCollision(name="self-collision", margin=MARGIN, arm_model=arm)
    ref = folding_reference(robot, duration=0.2, n=11)
    trace = dqlqr.simulate(
        robot,
        robot.home,
        ref,
        dqlqr.FeedforwardController(K),
        horizon=ref.duration,
        step=0.02,
        obstacles=(sc,),
    )
    arrays = figures.panel_arrays("run", trace)
    assert list(arrays["pair_labels"]) == [f"self-collision (closest of {len(arm.pairs)} pairs)"]
    np.testing.assert_allclose(arrays["margins"], [MARGIN])
    closest = [min(arm.pair_distances(q)) for q in trace.q]
    np.testing.assert_allclose(arrays["distances"][:, 0], closest, atol=1e-9)


def test_planes_spheres_and_coal_pairs_stack_in_one_set_of_rows(arms) -> None:
    """A plane and a sphere beside the self-collision and a box: their rows are the rows each
    gives alone, stacked (planes' and spheres' first), and so are their distances."""
    from dqlqr.constraints import Plane, Sphere

    robot, arm = arms["panda"]
    plane = Plane(name="floor", point=[0, 0, -0.2], normal=[0, 0, 1], margin=0.01)
    ball = Sphere(
        name="ball",
        center=[0.5, 0.3, 0.5],
        radius=0.1,
        margin=0.01,
        frames=("panda_hand_tcp", "panda_link5"),
        radii=(0.02, 0.05),
    )
    sc = SelfCollision(name="self-collision", margin=MARGIN, arm_model=arm)
    box = Box(
        name="box",
        center=[0.4, -0.3, 0.3],
        size=[0.1, 0.1, 0.1],
        margin=0.01,
        arm="collision",
        arm_model=arm,
    )
    both = ObstacleRows(robot, (plane, sc, ball, box))
    classic, coal_rows = ObstacleRows(robot, (plane, ball)), ObstacleRows(robot, (sc, box))
    rng = np.random.default_rng(8)
    for _ in range(5):
        q = np.asarray(robot.home) + 0.6 * rng.standard_normal(robot.nv)
        d, rows = both.evaluate(q)
        d1, r1 = classic.evaluate(q)
        d2, r2 = coal_rows.evaluate(q)
        assert d == d1 + d2
        np.testing.assert_array_equal(rows.A, np.vstack((r1.A, r2.A)))
        np.testing.assert_array_equal(rows.c, np.concatenate((r1.c, r2.c)))
    # the pairs name their obstacle by its place in the scenario
    names = [both.obstacles[i].name for i, _, _ in both.pairs]
    assert names[:3] == ["floor", "ball", "ball"]
    assert names.count("self-collision") == len(arm.pairs) and names.count("box") == len(
        arm.objects
    )


def test_broad_phase_from_the_run_before_bounds_from_below(arms) -> None:
    """With ``run``, the broad phase bounds each pair from the run's last evaluation too
    (``d' - R |q - q'|_1``): along a walk of small and large steps, the distances stay lower
    bounds of coal's, are coal's within detection, and the rows of this step's witness points
    are those made without the run's history."""
    robot, arm = arms["panda"]
    sc = SelfCollision(name="self", margin=MARGIN, arm_model=arm)
    walked, fresh = ObstacleRows(robot, (sc,)), ObstacleRows(robot, (sc,))
    n = len(arm.pairs)
    A, c = np.zeros((walked.n_rows, robot.nv)), np.zeros(walked.n_rows)
    A1, c1 = np.zeros_like(A), np.zeros_like(c)
    rng = np.random.default_rng(9)
    q = np.asarray(robot.home) + 0.5 * rng.standard_normal(robot.nv)
    rows = 0
    for k in range(60):
        q = q + (0.3 if k % 10 == 0 else 0.003) * rng.standard_normal(robot.nv)
        exact = np.array(arm.pair_distances(q))
        near = exact < 0.05
        for d in (walked.distances(q, run=0), walked.rows_into(q, A, c, run=(0, k))):
            d = np.array(d)
            assert np.all(d <= exact + 1e-9)
            np.testing.assert_allclose(d[near], exact[near], atol=1e-9)
        fresh.rows_into(q, A1, c1)
        np.testing.assert_allclose(A[:n], A1[:n], atol=1e-12)
        rows += int(np.count_nonzero(A[:n].any(axis=1)))
    assert rows > 20
