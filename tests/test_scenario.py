"""Scenarios (TOML -> objects) and sampled references (CSV / npz -> splines)."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dqlqr import dualquat as dq
from dqlqr.control import FeedforwardController, LQRController, ProportionalController
from dqlqr.disturbance import BaseDrift
from dqlqr.errors import ScenarioError, ScheduleError, TrajectoryError
from dqlqr.planner import plan
from dqlqr.robot import urdf_dir
from dqlqr.scenario import SCHEMA, Scenario, load_scenario
from dqlqr.trajectory import PaperTrajectory, SampledTrajectory
from dqlqr.weights import Weights
from reference_motion import (
    UR5_HORIZON,
    UR5_Q0,
    samples,
    ur5_motion,
    ur5_scenario,
    with_row_defect,
    write_csv,
    write_npz,
)

THETA0 = (0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0)
COMAU = '[robot]\nname = "comau_smart_six"\n'


def write(folder: Path, text: str, name: str = "scenario.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario("paper")


# --------------------------------------------------------------------------- built-in


def test_paper_builtin_is_section_iv(paper: Scenario) -> None:
    assert paper.robot.name == "comau_smart_six"
    np.testing.assert_array_equal(paper.q0, THETA0)
    assert isinstance(paper.trajectory, PaperTrajectory)
    assert paper.weights.describe() == Weights.paper(r=0.001).describe()
    assert (paper.horizon, paper.step, paper.n_steps) == (3.0, 0.001, 3000)
    assert (paper.controller_kind, paper.k, paper.solver) == ("lqr", 10.0, "euler")
    assert paper.disturbance is None and paper.modelled_disturbance is None
    assert paper.path is None and paper.name == "paper"
    assert paper.gain() == 0.001


def test_every_key_but_robot_defaults_to_the_paper(tmp_path: Path, paper: Scenario) -> None:
    scn = load_scenario(write(tmp_path, COMAU))
    got, want = scn.describe(), paper.describe()
    for d in (got, want):
        d.pop("name")
        d.pop("path")
    assert got == want
    assert scn.path == tmp_path / "scenario.toml"


def test_every_key(tmp_path: Path) -> None:
    text = (
        '[robot]\nname = "ur5"\nframe = "wrist_3_link"\nq0 = [0, -1.2, 1.6, -1.9, -1.57, 0.3]\n'
        "[time]\nhorizon = 2\nstep = 0.002\n"
        '[trajectory]\nkind = "paper"\ncenter = [0.5, 0.1, 0.3]\namplitude = 0.05\n'
        "orientation_offset = [0.0, 1.0, 0.0, 0.0]\n"
        "[weights]\ns = [1, 1, 1, 1, 2, 2, 2, 2]\nq = 1\n"
        "r = [[0, 0.01], [1, [1, 1, 1, 1, 2, 2, 2, 2]]]\n"
        '[controller]\nkind = "kff"\nk = 5\nsolver = "rk4"\nfeedforward = "desired"\n'
        "[disturbance]\nlinear = [0.01, 0, 0]\nangular = [0, 0, 0.1]\nmodelled = false\n"
    )
    scn = load_scenario(write(tmp_path, text))
    assert scn.robot.name == "ur5" and scn.robot.frame == "wrist_3_link"
    assert (scn.horizon, scn.step, scn.n_steps) == (2.0, 0.002, 1000)
    assert isinstance(scn.trajectory, PaperTrajectory)
    np.testing.assert_array_equal(scn.trajectory.center, [0.5, 0.1, 0.3])
    assert scn.trajectory.amplitude == 0.05
    np.testing.assert_array_equal(scn.weights.S, np.diag([1.0] * 4 + [2.0] * 4))
    np.testing.assert_array_equal(scn.weights.r.at(0.5), np.diag([0.505] * 4 + [1.005] * 4))
    assert (scn.controller_kind, scn.k, scn.solver, scn.feedforward) == (
        "kff",
        5.0,
        "rk4",
        "desired",
    )
    assert isinstance(scn.disturbance, BaseDrift) and not scn.disturbance_modelled
    assert scn.modelled_disturbance is None
    ctrl = scn.controller()
    assert isinstance(ctrl, FeedforwardController) and ctrl.feedforward == "desired"


def test_relative_paths_resolve_against_the_scenario_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "cfg"
    folder.mkdir()
    shutil.copy(urdf_dir() / "comau_smart_six.urdf", folder / "arm.urdf")
    write_csv(folder / "ref.csv", samples(PaperTrajectory(), 0.2))
    path = write(
        folder,
        '[robot]\nurdf = "arm.urdf"\nframe = "tool"\nq0 = [0, 0, -1.5707963267948966, 0, '
        '1.5707963267948966, 0]\n[time]\nhorizon = 0.2\n[trajectory]\nkind = "csv"\n'
        'path = "ref.csv"\n',
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    scn = load_scenario(path)
    assert scn.robot.urdf_path is not None and scn.robot.urdf_path.samefile(folder / "arm.urdf")
    assert isinstance(scn.trajectory, SampledTrajectory)
    assert Path(scn.trajectory.source).samefile(folder / "ref.csv")


def test_q0_defaults_to_the_builtin_home_and_is_required_otherwise(tmp_path: Path) -> None:
    scn = load_scenario(write(tmp_path, COMAU))
    np.testing.assert_array_equal(scn.q0, THETA0)
    ur5 = load_scenario(write(tmp_path, '[robot]\nname = "ur5"\n'))  # every built-in has one
    np.testing.assert_array_equal(ur5.q0, [0.0, -1.2, 1.6, -1.9, -1.57, 0.3])
    urdf = Path(__file__).resolve().parents[1] / "urdf" / "comau_smart_six.urdf"
    with pytest.raises(ScenarioError) as err:
        load_scenario(write(tmp_path, f'[robot]\nurdf = "{urdf}"\nframe = "tool"\n'))
    assert str(err.value) == (
        f"{tmp_path / 'scenario.toml'}: [robot] q0: missing; robot 'comau_smart_six' has no "
        "home configuration, expected 6 joint values (rad) for robot 'comau_smart_six', e.g. "
        "q0 = [0, 0, 0, 0, 0, 0]"
    )


# ------------------------------------------------------------------------------ errors

ERRORS = [
    ("[robot\n", "not valid TOML: Expected ']' at the end of a table declaration"),
    (COMAU + "[weights]\nrr = 1\n",
     '[weights] rr: unknown key, expected one of s, q, r, rate; did you mean "r"?'),
    (COMAU + "[weight]\nr = 1\n", "[weight]: unknown table, expected one of [robot], [time], "
     "[trajectory], [weights], [controller], [disturbance], [limits], [posture], [plant], "
     "[[obstacles]], [collisions], [ros2], [live]; "
     "did you mean [weights]?"),
    (COMAU + "horizon = 1\n", "did you mean [time] horizon?"),
    ("horizon = 1\n" + COMAU, "horizon: unknown top-level key"),
    (COMAU + '[weights]\nr = "abc"\n',
     '[weights] r: expected a number > 0, an 8-vector or (t, value) knots, got "abc"'),
    (COMAU + "[weights]\nr = 0\n", "[weights] r: expected a number > 0"),
    (COMAU + "[weights]\nr = [1, 1, 1, 1, 1, 1, 1, 0]\n",
     "[weights] r: expected a symmetric positive definite matrix"),
    (COMAU + "[weights]\nq = [[1, 1], [0, 1]]\n", "[weights] q: knot times must be strictly"),
    (COMAU + "[weights]\ns = [[0, 1], [1, 2]]\n", "[weights] s: the terminal weight S must be"),
    (COMAU + "[weights]\nq = -1\n", "[weights] q: expected a number >= 0"),
    (COMAU + '[time]\nhorizon = "3"\n',
     '[time] horizon: expected a number of seconds > 0, got "3"'),
    (COMAU + "[time]\nstep = 0.0007\n", "[time] step: 0.0007 s does not divide the horizon 3 s"),
    (COMAU + "[time]\nhorizon = true\n",
     "[time] horizon: expected a number of seconds > 0, got true"),
    ('[robot]\nname = "ur6"\n', "[robot] name: unknown robot 'ur6'. Did you mean 'ur5'? "
     "Built-in robots: comau_smart_six, ur3, ur5, ur10, panda, xarm7"),
    (COMAU + 'frame = "tol"\n', "[robot] frame: frame 'tol' is not in robot 'comau_smart_six'. "
     "Did you mean 'tool'? Frames that exist: base_link,"),
    ('[robot]\nurdf = "missing.urdf"\nframe = "tool"\n', "[robot] urdf: "),
    ("[robot]\n", "[robot]: expected either name = "),
    ("[time]\nhorizon = 1\n", "[robot]: missing; expected a [robot] table"),
    (COMAU + "q0 = [0, 0, 0]\n",
     "[robot] q0: expected 6 joint values (rad) for robot 'comau_smart_six', got 3 numbers"),
    (COMAU + "q0 = [0, 0, nan, 0, 0, 0]\n", "[robot] q0: expected 6 joint values (rad) for "
     "robot 'comau_smart_six', but entry 2 is NaN or infinity"),
    (COMAU + 'q0 = [0, 0, "a", 0, 0, 0]\n', "[robot] q0: expected 6 joint values"),
    (COMAU + 'package_dirs = ["."]\n', "[robot] package_dirs: only used with urdf"),
    (COMAU + '[trajectory]\nkind = "spline"\n',
     '[trajectory] kind: expected one of "paper", "csv", "npz", got "spline"'),
    (COMAU + '[trajectory]\nkind = "spline"\npath = "r.csv"\n',  # the kind first
     '[trajectory] kind: expected one of "paper", "csv", "npz", got "spline"'),
    (COMAU + '[plant]\nkind = "rigid"\nbandwidth = 100.0\n',
     '[plant] kind: expected one of "kinematic", "dynamic", "mujoco", got "rigid"'),
    (COMAU + '[plant]\ncontacts = false\n',  # kinematic: the kinds that read it, not "dynamic"
     '[plant] contacts: only used with kind = "mujoco", this is kind = "kinematic"'),
    (COMAU + '[plant]\nbandwidth = 100.0\n',
     '[plant] bandwidth: only used with kind = "dynamic" or "mujoco", this is kind = "kinematic"'),
    (COMAU + '[plant]\nkind = "dynamic"\nbandwith = 100.0\n',
     '[plant] bandwith: unknown key, expected one of kind, step, inner, bandwidth, '
     'torque_limits, latency, noise, seed; did you mean "bandwidth"?'),
    (f'[robot]\nurdf = "{urdf_dir() / "comau_smart_six.urdf"}"\nframe = "tool"\n'
     'locked_joints = ["joint_6", "joint_6"]\n',
     '[robot] locked_joints: "joint_6" is given twice; expected each name once'),
    (COMAU + '[trajectory]\nkind = "csv"\n', "[trajectory] path: missing"),
    (COMAU + '[trajectory]\nkind = "csv"\npath = "r.npz"\n',
     '[trajectory] path: r.npz looks like a .npz file but kind = "csv"'),
    (COMAU + '[trajectory]\npath = "r.csv"\n', '[trajectory] path: only used with kind = "csv"'),
    (COMAU + '[trajectory]\nkind = "csv"\npath = "r.csv"\ncenter = [0, 0, 0]\n',
     '[trajectory] center: only used with kind = "paper"'),
    (COMAU + '[trajectory]\nkind = "csv"\npath = "r.csv"\n',
     "[trajectory] path: r.csv: reference file not found"),
    (COMAU + "[trajectory]\ncenter = [0, 0]\n",
     "[trajectory] center: expected 3 coordinates in metres, got 2 numbers"),
    (COMAU + "[trajectory]\norientation_offset = [1, 1, 0, 0]\n",
     "[trajectory] orientation_offset: expected a unit quaternion [w, x, y, z]"),
    (COMAU + '[controller]\nkind = "pid"\n',
     '[controller] kind: expected one of "lqr", "k", "kff"'),
    (COMAU + '[controller]\nsolver = "rk45"\n', '[controller] solver: expected one of "euler", '
     '"rk4", "lsoda", got "rk45"; did you mean "rk4"?'),
    (COMAU + "[controller]\nk = -1\n", "[controller] k: expected a gain > 0, got -1"),
    (COMAU + "[disturbance]\nlinear = [0, 0]\n", "[disturbance] linear: expected 3 numbers in m/s"),
    (COMAU + '[disturbance]\nmodelled = "yes"\n',
     '[disturbance] modelled: expected true or false, got "yes"'),
    (COMAU + "weights = 1\n", "[robot] weights: unknown key, expected one of name, urdf"),
    (COMAU + "[weights.r]\nx = 1\n",
     "[weights] r: expected a number > 0, an 8-vector or (t, value) knots, got a table {x}"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "message"), ERRORS)
def test_errors_name_file_table_key_and_expectation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str, message: str
) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load_scenario("scenario.toml")
    msg = str(err.value)
    assert msg.startswith("scenario.toml: ")
    assert message in msg
    assert "\n" not in msg


def test_missing_unreadable_and_builtin_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError, match=r"^nope.toml: scenario file not found$"):
        load_scenario("nope.toml")
    with pytest.raises(ScenarioError, match="did you mean 'paper'"):
        load_scenario("papr")
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario("dir.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe[robot]")
    with pytest.raises(ScenarioError, match=r"not a TOML text file \(not UTF-8 at byte 0\)"):
        load_scenario("bin.toml")
    write(tmp_path, COMAU, "locked.toml")

    def denied(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(ScenarioError, match=r"^locked.toml: cannot read the scenario file "):
        load_scenario("locked.toml")


def test_schema_keys_are_documented() -> None:
    import dqlqr.scenario.toml as module

    for table, keys in SCHEMA.items():
        assert f"[{table}]" in str(module.__doc__)  # [[obstacles]] holds [obstacles]
        for key in keys:
            assert key in str(module.__doc__), key


# -------------------------------------------------------------------- overrides, factory


def test_overrides(paper: Scenario) -> None:
    scn = paper.with_overrides(r=0.05, k=3.0, horizon=1.0, step=0.002, solver="rk4", controller="k")
    assert scn.weights.r.describe() == 0.05 and scn.weights.q == paper.weights.q
    assert (scn.k, scn.horizon, scn.step, scn.solver, scn.controller_kind) == (
        3.0,
        1.0,
        0.002,
        "rk4",
        "k",
    )
    assert paper.with_overrides().describe() == paper.describe()
    assert paper.horizon == 3.0  # the original is unchanged
    for kwargs, message in [
        ({"r": -1.0}, "r: expected a number > 0"),
        ({"r": "x"}, "r: expected a number"),
        ({"k": 0.0}, "k: expected a finite gain > 0, got 0.0"),
        ({"horizon": float("nan")}, "horizon: expected a number of seconds > 0"),
        ({"step": 0.0007}, "step: 0.0007 s does not divide the horizon 3 s"),
        ({"solver": "rk45"}, "solver: expected one of euler, rk4, lsoda, got 'rk45'"),
        ({"controller": "pid"}, "controller: expected one of lqr, k, kff, got 'pid'"),
    ]:
        with pytest.raises(ScenarioError) as err:
            paper.with_overrides(**kwargs)
        assert str(err.value).startswith(message), str(err.value)


def test_controller_factory_and_plan(paper: Scenario) -> None:
    short = paper.with_overrides(horizon=0.2)
    schedule = short.plan()
    want = plan(PaperTrajectory(), Weights.paper(), horizon=0.2, step=0.001)
    np.testing.assert_array_equal(schedule.P, want.P)
    np.testing.assert_array_equal(schedule.xi, want.xi)
    ctrl = short.controller(schedule)
    assert isinstance(ctrl, LQRController) and ctrl.schedule is schedule
    assert isinstance(short.controller(), LQRController)
    assert isinstance(short.with_overrides(controller="k").controller(), ProportionalController)
    assert isinstance(short.with_overrides(controller="kff").controller(), FeedforwardController)
    with pytest.raises(ScheduleError, match="only the lqr controller plays a schedule"):
        short.with_overrides(controller="k").controller(schedule)
    for other, part in [
        (short.with_overrides(r=0.1), "weights differ"),
        (short.with_overrides(horizon=0.3), "horizon differs"),
        (
            dataclasses.replace(short, trajectory=PaperTrajectory(amplitude=0.2)),
            "reference differs",
        ),
    ]:
        with pytest.raises(ScheduleError, match=part):
            other.controller(schedule)
    # another step of the same horizon: refused as the grid, played between the knots
    coarser = short.with_overrides(step=0.002)
    with pytest.raises(ScheduleError, match="step differs"):
        coarser.check_schedule(schedule)
    assert coarser.controller(schedule).schedule is schedule
    trace = short.simulate(ctrl)
    assert trace.meta["scenario"] == "paper" and trace.t.size == 201


def test_modelled_disturbance_enters_the_plan(tmp_path: Path) -> None:
    drift = "[disturbance]\nlinear = [0.05, 0, 0]\n"
    scn = load_scenario(write(tmp_path, COMAU + "[time]\nhorizon = 0.2\n" + drift))
    assert scn.disturbance_modelled and scn.modelled_disturbance is scn.disturbance
    assert scn.plan().meta["disturbance_hash"] is not None
    unmodelled = dataclasses.replace(scn, disturbance_modelled=False)
    with pytest.raises(ScheduleError, match="disturbance differs"):
        unmodelled.controller(scn.plan())


# ------------------------------------------------------------------ sampled references


def paper_columns(horizon: float = 0.2) -> dict[str, np.ndarray]:
    return samples(PaperTrajectory(), horizon)


def test_sampled_matches_the_analytic_reference() -> None:
    ref = PaperTrajectory()
    cols = paper_columns(3.0)
    st = SampledTrajectory(
        cols["t"],
        np.stack([cols["x"], cols["y"], cols["z"]], 1),
        np.stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]], 1),
        sign_reference=ref.sample(0.0)[0],
    )
    t = np.linspace(0.0, 3.0, 7001)  # knots and points between them
    h, dh = st.sample(t)
    hw, dhw = ref.sample(t)
    np.testing.assert_allclose(h, hw, atol=1e-6)
    inner = (t > 0.02) & (t < 2.98)  # the rotation spline's natural ends settle in ~10 samples
    np.testing.assert_allclose(dh[inner], dhw[inner], atol=1e-7)
    assert dq.is_unit(h, atol=1e-12)
    assert np.all(np.sum(h[1:, :4] * h[:-1, :4], axis=1) > 0)
    assert st.sample(1.5)[0].shape == (8,)


def test_sampled_derivative_is_the_splines_exact_derivative() -> None:
    st = SampledTrajectory.from_file(write_csv_tmp(paper_columns(0.3)))
    t = np.linspace(0.001, 0.299, 523)
    _, dh = st.sample(t)
    d = 1e-6
    fd = (st.sample(t + d)[0] - st.sample(t - d)[0]) / (2 * d)
    np.testing.assert_allclose(dh, fd, atol=2e-8)


def write_csv_tmp(cols: dict[str, np.ndarray]) -> Path:
    import tempfile

    folder = Path(tempfile.mkdtemp())
    return write_csv(folder / "ref.csv", cols)


def test_row_signs_do_not_matter_and_npz_equals_csv(tmp_path: Path) -> None:
    cols = paper_columns(0.3)
    flipped = samples(PaperTrajectory(), 0.3, flip_seed=7)
    assert np.any(flipped["qw"] != cols["qw"])
    t = np.arange(301) * 0.001
    a = SampledTrajectory.from_file(write_csv(tmp_path / "a.csv", cols))
    b = SampledTrajectory.from_file(write_csv(tmp_path / "b.csv", flipped))
    c = SampledTrajectory.from_file(write_npz(tmp_path / "c.npz", flipped))
    for other in (b, c):
        for x, y in zip(a.sample(t), other.sample(t), strict=True):
            np.testing.assert_array_equal(x, y)
    assert (a.describe()["kind"], c.describe()["kind"]) == ("csv", "npz")
    # the first row's first component above 1e-9 is positive, unless a reference is given
    assert a.orientations[0][np.argmax(np.abs(a.orientations[0]) > 1e-9)] > 0
    ref = -a.orientations[0]
    d = SampledTrajectory.from_file(tmp_path / "b.csv", sign_reference=ref)
    np.testing.assert_array_equal(d.sample(t)[0], -a.sample(t)[0])


def test_columns_in_any_order_and_norms_near_one_are_normalised(tmp_path: Path) -> None:
    cols = paper_columns(0.1)
    order = ["qz", "t", "x", "qw", "y", "z", "qx", "qy"]
    table = np.stack([cols[k] for k in order], 1)
    table[:, [0, 3, 6, 7]] *= 1 + 5e-7
    path = tmp_path / "ref.csv"
    np.savetxt(path, table, delimiter=",", header=",".join(order), comments="", fmt="%.17g")
    st = SampledTrajectory.from_file(path)
    plain = SampledTrajectory.from_file(write_csv(tmp_path / "plain.csv", cols))
    t = np.linspace(0, 0.1, 41)
    np.testing.assert_allclose(st.sample(t)[0], plain.sample(t)[0], atol=1e-14)


def bad_csv(tmp_path: Path, edit: str) -> Path:
    cols = with_row_defect(paper_columns(0.1), edit)
    path = tmp_path / "ref.csv"
    if edit == "nan":
        cols["y"][2] = np.nan
    elif edit == "late":
        cols["t"] = cols["t"] + 0.01
    if edit in ("missing", "unknown", "cell", "fields", "empty"):
        write_csv(path, cols)
        lines = path.read_text().splitlines()
        if edit == "missing":
            lines = [",".join(line.split(",")[:7]) for line in lines]
        elif edit == "unknown":
            lines[0] = lines[0].replace("qw", "qW")
        elif edit == "cell":
            parts = lines[3].split(",")
            parts[2] = "abc"
            lines[3] = ",".join(parts)
        elif edit == "fields":
            lines[4] += ",1"
        else:
            lines = []
        path.write_text("\n".join(lines) + "\n")
        return path
    return write_csv(path, cols)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ("nonincreasing", "ref.csv: row 6, line 7: t = 0.004 s is not greater than the previous "
         "row's t = 0.004 s; expected strictly increasing times"),
        ("short", "ref.csv: 3 rows, expected at least 4"),
        ("nonunit", "ref.csv: row 10, line 11: quaternion [qw, qx, qy, qz] = "),
        ("nan", "ref.csv: row 3, line 4: x, y, z must be finite numbers"),
        ("late", "ref.csv: the first row is at t = 0.01 s, expected t <= 0"),
        ("missing", "ref.csv: missing column qz; expected the header t,x,y,z,qw,qx,qy,qz"),
        ("unknown", "ref.csv: unknown column 'qW' (did you mean 'qw'?)"),
        ("cell", "ref.csv: row 3, line 4: y = 'abc' is not a number"),
        ("fields", "ref.csv: row 4, line 5: 9 fields, expected 8"),
        ("empty", "ref.csv: empty file"),
    ],
)  # fmt: skip
def test_csv_refusals(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, edit: str, message: str
) -> None:
    monkeypatch.chdir(tmp_path)
    bad_csv(tmp_path, edit)
    with pytest.raises(TrajectoryError) as err:
        SampledTrajectory.from_file("ref.csv")
    assert message in str(err.value)
    if edit == "nonunit":
        assert "has norm 1.0" in str(err.value) and "within 0.001 of 1" in str(err.value)


def test_npz_refusals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    good = write_npz(tmp_path / "good.npz", paper_columns(0.1)).read_bytes()
    (tmp_path / "cut.npz").write_bytes(good[: len(good) // 2])
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 64)
    cols = paper_columns(0.1)
    del cols["qz"]
    write_npz(tmp_path / "lacks.npz", cols)
    np.save(tmp_path / "single.npy", np.zeros(3))
    (tmp_path / "single.npy").rename(tmp_path / "single.npz")
    for name, message in [
        ("cut.npz", "cut.npz is not a valid .npz reference (corrupted or truncated?)"),
        ("junk.npz", "junk.npz is not a valid .npz reference (corrupted or truncated?)"),
        (
            "lacks.npz",
            "lacks.npz: it lacks the arrays ['qz'] (has ['qw', 'qx', 'qy', 't', 'x', 'y', 'z'])",
        ),
        ("single.npz", "single.npz is a single .npy array, not an .npz reference"),
        ("none.npz", "none.npz: reference file not found"),
    ]:
        with pytest.raises(TrajectoryError) as err:
            SampledTrajectory.from_file(name)
        assert message in str(err.value), str(err.value)


def test_sampled_reference_must_cover_the_horizon(tmp_path: Path) -> None:
    write_csv(tmp_path / "ref.csv", paper_columns(0.2))
    text = COMAU + '[time]\nhorizon = 0.3\n[trajectory]\nkind = "csv"\npath = "ref.csv"\n'
    with pytest.raises(
        ScenarioError, match=r"ref.csv covers \[0, 0.2\] s, shorter than the horizon"
    ):
        load_scenario(write(tmp_path, text))
    scn = load_scenario(write(tmp_path, text.replace("0.3", "0.2")))
    with pytest.raises(ScenarioError, match=r"^horizon: .*covers \[0, 0.2\] s"):
        scn.with_overrides(horizon=0.5)


# -------------------------------------------------- acceptance: UR5, CSV vs analytic


def test_ur5_csv_reference_matches_the_analytic_one(tmp_path: Path) -> None:
    motion = ur5_motion()
    cols = samples(motion, UR5_HORIZON)
    assert np.all(cols["qw"] >= 0)  # as written by many tools; the robot's sign has qw < 0
    write_csv(tmp_path / "ref.csv", cols)
    write_csv(tmp_path / "flipped.csv", samples(motion, UR5_HORIZON, flip_seed=3))
    scn = load_scenario(ur5_scenario(tmp_path, "ref.csv"))
    np.testing.assert_array_equal(scn.q0, UR5_Q0)
    analytic = dataclasses.replace(scn, trajectory=motion)
    csv = scn.simulate().meta["metrics"]
    exact = analytic.simulate().meta["metrics"]
    assert abs(csv["error"] - exact["error"]) <= 0.005 * exact["error"]
    assert abs(csv["error"] - exact["error"]) <= 1e-8 * exact["error"]  # what it really is
    assert scn.start_alignment() > 0.9

    flipped = load_scenario(ur5_scenario(tmp_path, "flipped.csv"))
    assert flipped.simulate().meta["metrics"] == csv  # bit-identical

    # the sign taken from the data alone puts this reference on the far side of the robot
    data_sign = load_scenario(ur5_scenario(tmp_path, "ref.csv", 'sign = "data"\n'))
    assert data_sign.start_alignment() < -0.9


def test_a_gain_error_blames_what_made_it_fail(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The option that set the gain, else an option that made it fail at its step, else (the
    file alone fails too) the file's own key: never an option the user did not type, nor one
    that changes nothing the failing gain depends on (``--controller`` for a posture gain)."""
    monkeypatch.chdir(tmp_path)
    write(tmp_path, '[robot]\nname = "panda"\n[time]\nhorizon = 0.05\n[posture]\ngain = 2500.0\n')
    scn = load_scenario("scenario.toml", check_gains=False)
    with pytest.raises(ScenarioError, match=r"^scenario.toml: \[posture\] gain: 2500 1/s cannot"):
        scn.with_overrides(controller="k", k=5.0)
    write(tmp_path, '[robot]\nname = "panda"\n[time]\nhorizon = 0.05\n[posture]\ngain = 250.0\n')
    scn = load_scenario("scenario.toml", check_gains=False)
    with pytest.raises(ScenarioError, match=r"^step: \[posture\] gain = 250 1/s cannot .* 0.01 s"):
        scn.with_overrides(controller="k", step=0.01)
    write(tmp_path, COMAU + "[controller]\nk = 3000.0\n")  # lqr: k not read
    scn = load_scenario("scenario.toml", check_gains=False)
    with pytest.raises(ScenarioError, match=r"^controller: \[controller\] k = 3000 1/s"):
        scn.with_overrides(controller="kff", horizon=0.5)
    with pytest.raises(ScenarioError, match=r"^k: \[controller\] k = 3000 1/s"):
        scn.with_overrides(controller="kff", k=3000.0)
