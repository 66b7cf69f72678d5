"""A new user's first hour (issue 15): every class of trouble, through the installed ``dqlqr``.

Each bad input runs through the ``dqlqr`` script in a subprocess (and in-process), must exit 2
(or 1 for a run that cannot work) with one line on stderr, print nothing on stdout, and leave
every file as it was, inputs byte for byte. The error catalogue (docs/reference/errors.md)
lists each message.
"""

from __future__ import annotations

import json
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import dqlqr
from dqlqr import dualquat as dq
from test_cli import (
    DQLQR,
    ERRORS,
    README,
    Case,
    assert_refused,
    listing,
    run_runner,
    run_script,
    uncatalogued,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
KINOVA_URDF = EXAMPLES / "kinova" / "kinova.urdf"
KINOVA_FRAME = "j2s6s200_end_effector"
KINOVA_START = [0.02, 2.88, 1.32, -2.05, 1.38, 0.02]


# ----------------------------------------------------------------------------- set-ups


def kinova_folder(folder: Path, *, horizon: float = 0.2, extra: str = "", q0: str = "") -> Path:
    """The kinova example (URDF, reference, scenario) copied into ``folder``, shortened."""
    for name in ("kinova.urdf", "ref.csv"):
        shutil.copy(EXAMPLES / "kinova" / name, folder / name)
    text = (EXAMPLES / "kinova" / "kinova.toml").read_text()
    text = text.replace("horizon = 2.0", f"horizon = {horizon}")
    if q0:
        text = re.sub(r"^q0 = .*$", f"q0 = {q0}", text, flags=re.M)
    (folder / "kinova.toml").write_text(text + extra)
    return folder / "kinova.toml"


def ur5_folder(folder: Path, *, horizon: float = 0.2, q0: list[float] | None = None) -> Path:
    """The tutorial's UR5 example (its reference written by the examples' script), shortened."""
    sys.path.insert(0, str(EXAMPLES))
    try:
        import make_references
    finally:
        sys.path.remove(str(EXAMPLES))
    load, angles, _, step, radius, swing, _ = make_references.EXAMPLES["ur5"]
    robot = dqlqr.load_robot(**load)
    rows = make_references.wobble_samples(
        robot.pose(robot.configuration(angles)), 0.3, step, radius, swing
    )
    write_rows(folder / "ref.csv", rows)
    text = (
        (EXAMPLES / "ur5" / "ur5.toml").read_text().replace("horizon = 2.0", f"horizon = {horizon}")
    )
    if q0 is not None:
        text = re.sub(r"^q0 = .*$", f"q0 = {[float(x) for x in q0]}", text, flags=re.M)
    (folder / "ur5.toml").write_text(text)
    return folder / "ur5.toml"


def write_rows(path: Path, rows: np.ndarray, **savetxt: object) -> Path:
    options: dict[str, object] = {
        "delimiter": ",",
        "header": "t,x,y,z,qw,qx,qy,qz",
        "comments": "",
        "fmt": "%.17g",
    }
    options.update(savetxt)
    np.savetxt(path, rows, **options)  # type: ignore[arg-type]
    return path


def comau_csv(folder: Path) -> None:
    """A COMAU scenario on the paper's reference sampled into ref.csv (0.2 s)."""
    from reference_motion import samples, write_csv

    write_csv(folder / "ref.csv", samples(dqlqr.PaperTrajectory(), 0.2))
    (folder / "scenario.toml").write_text(
        '[robot]\nname = "comau_smart_six"\n[time]\nhorizon = 0.2\n'
        '[trajectory]\nkind = "csv"\npath = "ref.csv"\n'
    )


def a_trace(folder: Path, name: str = "t.npz") -> None:
    dqlqr.load_scenario("paper").with_overrides(horizon=0.05).simulate().save(folder / name)


def a_schedule(folder: Path, name: str = "s.npz") -> None:
    dqlqr.load_scenario("paper").with_overrides(horizon=0.2).plan().save(folder / name)


def both(*makers: Callable[[Path], object]) -> Callable[[Path], None]:
    def make(folder: Path) -> None:
        for m in makers:
            m(folder)

    return make


def symlink(name: str, target: str) -> Callable[[Path], None]:
    return lambda folder: (folder / name).symlink_to(target)


def hardlink(name: str, target: str) -> Callable[[Path], None]:
    return lambda folder: os.link(folder / target, folder / name)


def edit_kinova(folder: Path, old: str, new: str) -> None:
    path = kinova_folder(folder)
    path.write_text(path.read_text().replace(old, new))


def kinova(**kw: object) -> Callable[[Path], None]:
    return lambda folder: kinova_folder(folder, **kw)  # type: ignore[arg-type]


def ref_variant(text: Callable[[str], str | bytes]) -> Callable[[Path], None]:
    """comau_csv, then ref.csv rewritten by ``text`` (its CSV text in, new content out)."""

    def make(folder: Path) -> None:
        comau_csv(folder)
        new = text((folder / "ref.csv").read_text())
        if isinstance(new, bytes):
            (folder / "ref.csv").write_bytes(new)
        else:
            (folder / "ref.csv").write_text(new)

    return make


SIM = ["simulate", "scenario.toml"]
KIN = ["simulate", "kinova.toml"]

CASES = [
    # 1. an output never replaces an input, however it is spelled
    Case("output is the scenario's reference", [*SIM, "--csv", "ref.csv"],
         ["--csv ref.csv: is the scenario's reference this command reads (", "an output never "
          "replaces an input"], comau_csv),
    Case("output is the reference, spelled absolutely", [*SIM, "--csv", "ABS/ref.csv"],
         ["is the scenario's reference this command reads"], comau_csv),
    Case("output is the reference, through a symlink", [*SIM, "--csv", "link.csv"],
         ["--csv link.csv: is the scenario's reference this command reads"],
         both(comau_csv, symlink("link.csv", "ref.csv"))),
    Case("output is the reference, through a hard link", [*SIM, "--csv", "hard.csv"],
         ["--csv hard.csv: is the scenario's reference this command reads"],
         both(comau_csv, hardlink("hard.csv", "ref.csv"))),
    Case("output is the reference, through ..", [*SIM, "--csv", "sub/../ref.csv"],
         ["is the scenario's reference this command reads"],
         both(comau_csv, lambda f: (f / "sub").mkdir())),
    Case("output is the scenario", [*SIM, "--out", "scn.npz"],
         ["--out scn.npz: is the scenario this command reads"],
         both(comau_csv, symlink("scn.npz", "scenario.toml"))),
    Case("output is the URDF", [*KIN, "--html", "arm.html"],
         ["--html arm.html: is the robot's URDF this command reads"],
         both(kinova(), symlink("arm.html", "kinova.urdf"))),
    Case("output is the --schedule", ["simulate", "--horizon", "0.2", "--schedule", "s.npz",
                                      "--out", "s.npz"],
         ["--out s.npz: is the --schedule this command reads"], a_schedule),
    Case("output is the trace viewed", ["view", "t.npz", "--html", "t.html"],
         ["--html t.html: is the trace this command reads"],
         both(a_trace, symlink("t.html", "t.npz"))),
    Case("plan over its scenario", ["plan", "scenario.toml", "-o", "scn.npz"],
         ["--out scn.npz: is the scenario this command reads"],
         both(comau_csv, symlink("scn.npz", "scenario.toml"))),
    Case("--csv with the .npz suffix", ["simulate", "--horizon", "0.2", "--csv", "trace.npz"],
         ["--csv trace.npz: expected a file name ending in .csv, got .npz"]),
    Case("--out with the .csv suffix", ["simulate", "--horizon", "0.2", "--out", "trace.csv"],
         ["--out trace.csv: expected a file name ending in .npz, got .csv"]),
    Case("plan -o without a suffix", ["plan", "--horizon", "0.2", "-o", "schedule"],
         ["--out schedule: expected a file name ending in .npz, got no suffix"]),
    Case("--html with another suffix", ["view", "t.npz", "--html", "p.htm"],
         ["--html p.htm: expected a file name ending in .html, got .htm"], a_trace),
    # 2. continuous joints
    Case("continuous joint pair off the unit circle", KIN,
         ["kinova.toml: [robot] q0: entries 0, 1 are the (cos, sin) pair of the continuous joint "
          "'j2s6s200_joint_1' of robot 'kinova', [0.5, 0.5] has norm 0.707107, expected 1"],
         kinova(q0="[0.5, 0.5, 2.88, 1.32, -0.46, -0.89, 1.38, 1.0, 0.0]")),
    Case("continuous joint pair (0, 0)", KIN,
         ["kinova.toml: [robot] q0: entries 7, 8 are the (cos, sin) pair of the continuous "
          "joint 'j2s6s200_joint_6'", "has norm 0, expected 1"],
         kinova(q0="[1.0, 0.0, 2.88, 1.32, 1.0, 0.0, 1.38, 0.0, 0.0]")),
    Case("q0 neither angles nor coordinates", KIN,
         ["kinova.toml: [robot] q0: expected 6 joint angles (rad, one per joint) for robot "
          "'kinova', or its 9 configuration coordinates with a (cos, sin) pair per continuous "
          "joint, got 7 numbers"], kinova(q0="[0, 0, 0, 0, 0, 0, 0]")),
    # 4. files other tools write
    Case("reference in UTF-16", SIM,
         ["scenario.toml: [trajectory] path: ref.csv: is UTF-16 text (a spreadsheet's 'Unicode "
          "text' export?); expected a CSV in UTF-8 with the header t,x,y,z,qw,qx,qy,qz"],
         ref_variant(lambda s: s.encode("utf-16"))),
    Case("reference with mixed separators", SIM,
         ["ref.csv: row 1, line 2: 1 fields, expected 8 (t,x,y,z,qw,qx,qy,qz); the header is "
          "separated by semicolons but this row by commas"],
         ref_variant(lambda s: s.replace(",", ";", 7))),
    Case("reference with one unknown column", SIM,
         ["ref.csv: unknown column 'time'; expected the header "
          "t,x,y,z,qw,qx,qy,qz"], ref_variant(lambda s: "time" + s[1:])),
    # 5. the wrong kind of file
    Case("view a reference CSV", ["view", "ref.csv"],
         ["ref.csv: is a CSV text file, not a trace; expected a trace written by `dqlqr "
          "simulate --out`"], comau_csv),
    Case("view a schedule", ["view", "s.npz"],
         ["s.npz: is a schedule (written by dqlqr plan), not a trace"], a_schedule),
    Case("--schedule given a trace", ["simulate", "--horizon", "0.2", "--schedule", "t.npz"],
         ["--schedule t.npz: is a trace (written by dqlqr simulate --out), not a schedule; "
          "expected a schedule written by `dqlqr plan -o`"], a_trace),
    Case("--schedule given a reference", ["simulate", "--horizon", "0.2", "--schedule",
                                          "ref.csv"],
         ["--schedule ref.csv: is a CSV text file, not a schedule"], comau_csv),
    Case("a trace as the scenario", ["simulate", "t.npz"],
         ["t.npz: is a trace (written by dqlqr simulate --out), not a scenario; expected a "
          "scenario .toml file"], a_trace),
    Case("a trace as the reference", SIM,
         ["scenario.toml: [trajectory] path: ref.csv: is a trace (written by dqlqr simulate "
          "--out), not a CSV reference"],
         both(comau_csv, lambda f: a_trace(f, "ref.csv"))),
    Case("output folder is a file", ["simulate", "--horizon", "0.2", "--out", "notes.txt/t.npz"],
         ["--out notes.txt/t.npz: the output folder notes.txt is a file, not a folder"],
         lambda f: (f / "notes.txt").write_text("x")),
    # 6. silent mistakes
    Case("package_dirs entry that does not exist", KIN,
         ["kinova.toml: [robot] package_dirs: meshes: no such folder; expected folders that "
          "contain the package:// folders"],
         lambda f: edit_kinova(f, 'frame = "j2s6s200_end_effector"',
                               'frame = "j2s6s200_end_effector"\npackage_dirs = ["meshes"]')),
    Case("tool frame no joint moves", KIN,
         ["kinova.toml: [robot] frame: frame 'j2s6s200_link_base' of robot 'kinova' is fixed to "
          "the base: no joint moves it, so the controller could never move it; expected a frame "
          "on the arm, e.g."],
         lambda f: edit_kinova(f, '"j2s6s200_end_effector"', '"j2s6s200_link_base"')),
    # 9. small things
    Case("a built-in robot misspelled", SIM,
         ["scenario.toml: [robot] name: unknown robot 'UR6'. Did you mean 'ur5'?"],
         lambda f: (f / "scenario.toml").write_text('[robot]\nname = "UR6"\n')),
]  # fmt: skip


def run_case(folder: Path, case: Case, via: str) -> None:
    case.setup(folder)
    args = [a.replace("ABS", str(folder)) for a in case.args]
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    names = listing(folder)
    assert_refused(*(run_script if via == "script" else run_runner)(args, folder), case.expect)
    assert listing(folder) == names
    for p, data in before.items():
        assert p.read_bytes() == data, f"{p} changed"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_through_the_script(tmp_path: Path, case: Case) -> None:
    run_case(tmp_path, case, "script")


@pytest.mark.parametrize("case", CASES[:6], ids=[c.id for c in CASES[:6]])
def test_bad_input_in_process(tmp_path: Path, case: Case) -> None:
    run_case(tmp_path, case, "runner")


def test_readme_catalogues_every_case(tmp_path: Path) -> None:
    def shown(message: str, folder: Path) -> str:  # the folder as ABS, other paths elided
        return re.sub(r"\(/[^)]*\)", "(...)", message.replace(str(folder), "ABS"))

    missing = uncatalogued(CASES, tmp_path, shown)
    assert not missing, f"{ERRORS.name} <!-- errors --> lacks these rows:\n" + "\n".join(missing)


# ------------------------------------------------------------------- 1. no lost files


def test_the_reference_survives_every_spelling(tmp_path: Path) -> None:
    """The issue's case, end to end: the reference is refused as an output and still runs."""
    comau_csv(tmp_path)
    before = (tmp_path / "ref.csv").read_bytes()
    for spelling in ("ref.csv", "./ref.csv", str(tmp_path / "ref.csv")):
        code, _, err = run_script([*SIM, "--csv", spelling], tmp_path)
        assert code == 2 and "is the scenario's reference" in err, err
    assert (tmp_path / "ref.csv").read_bytes() == before
    code, _, err = run_script([*SIM, "--csv", "trace.csv"], tmp_path)
    assert code == 0, err
    assert (tmp_path / "ref.csv").read_bytes() == before


# ------------------------------------------------------------- 2. continuous joints


def test_joint_angles_are_the_cos_sin_pairs_of_continuous_joints() -> None:
    robot = dqlqr.load_robot(urdf=KINOVA_URDF, frame=KINOVA_FRAME)
    assert (robot.nq, robot.nv) == (9, 6)
    angles = np.array([2.5, 2.88, 1.32, -3.0, 1.38, 0.7])
    q = robot.configuration(angles)
    # independent ground truth: the URDF's continuous joints 1, 4, 6 as (cos, sin)
    expect = [math.cos(2.5), math.sin(2.5), 2.88, 1.32, math.cos(-3.0), math.sin(-3.0), 1.38,
              math.cos(0.7), math.sin(0.7)]  # fmt: skip
    np.testing.assert_allclose(q, expect, rtol=0, atol=1e-15)
    np.testing.assert_allclose(robot.angles(q), angles, atol=1e-14)
    # a full turn of a continuous joint is the same configuration, so the same pose
    turned = robot.configuration(angles + [2 * math.pi, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(turned, q, atol=1e-14)
    # the pose's derivative along one joint angle is the Jacobian's column (finite difference)
    d = 1e-6
    for j in range(robot.nv):
        step = np.zeros(robot.nv)
        step[j] = d
        fd = (robot.pose(robot.configuration(angles + step)) - robot.pose(q)) / d
        np.testing.assert_allclose(fd, robot.pose_jacobian(q)[:, j], atol=1e-5)
    # the API takes angles where it takes q0
    names = robot.coordinate_names()
    assert names[0][:2] == ["j2s6s200_joint_1.cos", "j2s6s200_joint_1.sin"]
    assert names[1][0] == "j2s6s200_joint_1" and len(names[1]) == 6
    with pytest.raises(dqlqr.DqlqrError, match="'j2s6s200_joint_4'"):
        robot.check_q([1, 0, 2.88, 1.32, 0.6, 0.6, 1.38, 1, 0])


def test_a_kinova_runs_from_joint_angles_as_from_its_coordinates(tmp_path: Path) -> None:
    """6 angles and the 9 coordinates they stand for give the same run, bit for bit; the trace
    CSV's columns are named by joint, and its cos/sin columns stay on the unit circle."""
    kinova_folder(tmp_path)
    code, out, err = run_script([*KIN, "--json", "--csv", "angles.csv"], tmp_path)
    assert code == 0, err
    by_angles = json.loads(out)
    robot = dqlqr.load_robot(urdf=KINOVA_URDF, frame=KINOVA_FRAME)
    q = robot.configuration(KINOVA_START)
    kinova_folder(tmp_path, q0="[" + ", ".join(repr(float(x)) for x in q) + "]")
    code, out, err = run_script([*KIN, "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["metrics"] == by_angles["metrics"]
    assert by_angles["metrics"]["error"] < 0.01  # it tracks
    header = (tmp_path / "angles.csv").read_text().splitlines()[0].split(",")
    assert header[1:4] == ["q_j2s6s200_joint_1.cos", "q_j2s6s200_joint_1.sin",
                           "q_j2s6s200_joint_2"]  # fmt: skip
    assert "qdot_j2s6s200_joint_6" in header
    table = np.loadtxt(tmp_path / "angles.csv", delimiter=",", skiprows=1)
    pair = table[
        :, [header.index("q_j2s6s200_joint_4.cos"), header.index("q_j2s6s200_joint_4.sin")]
    ]
    np.testing.assert_allclose(np.hypot(pair[:, 0], pair[:, 1]), 1.0, atol=1e-12)


def test_simulate_takes_joint_angles(tmp_path: Path) -> None:
    robot = dqlqr.load_robot(urdf=KINOVA_URDF, frame=KINOVA_FRAME)
    q0 = robot.configuration(KINOVA_START)
    target = dqlqr.trajectory.ConstantTrajectory(robot.pose(robot.configuration(
        [0.0, 2.9, 1.3, -2.07, 1.4, 0.0])))  # fmt: skip
    ctrl = dqlqr.ProportionalController(10.0)
    a = dqlqr.simulate(robot, KINOVA_START, target, ctrl, horizon=0.05, step=0.001)
    b = dqlqr.simulate(robot, q0, target, ctrl, horizon=0.05, step=0.001)
    np.testing.assert_array_equal(a.q, b.q)


# --------------------------------------------------- 3. a schedule reused on another start


def test_a_schedule_plays_from_a_start_a_full_turn_away(tmp_path: Path) -> None:
    """A full turn of the UR5's first joint flips the sign of h(q0) and so of the sampled
    reference; the schedule (P, xi) does not change, and it is accepted, giving the same run
    as planning again."""
    start = [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]
    ur5_folder(tmp_path, q0=start)
    assert run_script(["plan", "ur5.toml", "-o", "s.npz"], tmp_path)[0] == 0
    turned = [start[0] + 2 * math.pi, *start[1:]]
    ur5_folder(tmp_path, q0=turned)
    code, out, err = run_script(["simulate", "ur5.toml", "--schedule", "s.npz", "--json"], tmp_path)
    assert code == 0, err
    code, fresh, err = run_script(["simulate", "ur5.toml", "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["metrics"] == json.loads(fresh)["metrics"]
    scn = dqlqr.load_scenario(tmp_path / "ur5.toml")
    assert scn.start_alignment() > 0  # the reference was turned to the new start's side
    planned = dqlqr.Schedule.load(tmp_path / "s.npz")
    again = scn.plan()
    np.testing.assert_array_equal(planned.P, again.P)
    np.testing.assert_array_equal(planned.xi, again.xi)


def test_a_reference_file_edited_after_planning_says_so(tmp_path: Path) -> None:
    comau_csv(tmp_path)
    assert run_script(["plan", "scenario.toml", "-o", "s.npz"], tmp_path)[0] == 0
    lines = (tmp_path / "ref.csv").read_text().splitlines()
    cells = lines[50].split(",")
    cells[1] = repr(float(cells[1]) + 1e-3)
    lines[50] = ",".join(cells)
    (tmp_path / "ref.csv").write_text("\n".join(lines) + "\n")
    code, _, err = run_script([*SIM, "--schedule", "s.npz"], tmp_path)
    assert code == 2
    assert "reference differs: a schedule depends only on the reference samples" in err
    assert "the descriptions are equal" in err and "a file edited since planning?" in err


# -------------------------------------------------------------- 4. files of other tools


def test_reference_files_as_other_tools_write_them(tmp_path: Path) -> None:
    """BOM, np.savetxt's '# ' header and default spaces, pandas' index column, ';' with a
    decimal comma, tabs: each gives the same run as the plain CSV, to the last digit."""
    comau_csv(tmp_path)
    plain = (tmp_path / "ref.csv").read_text()
    rows = np.loadtxt(tmp_path / "ref.csv", delimiter=",", skiprows=1)
    code, out, err = run_script([*SIM, "--json"], tmp_path)
    assert code == 0, err
    want = json.loads(out)["metrics"]
    header = "t,x,y,z,qw,qx,qy,qz"
    lines = plain.splitlines()
    variants = {
        "bom": "\ufeff" + plain,
        "savetxt": None,  # np.savetxt's defaults: '# ' before the header, spaces
        "pandas": ","
        + lines[0]
        + "\n"
        + "\n".join(f"{i},{line}" for i, line in enumerate(lines[1:]))
        + "\n",
        "semicolon": "\n".join(line.replace(",", ";") for line in lines).replace(".", ",") + "\n",
        "tab": "\n".join(line.replace(",", "\t") for line in lines) + "\n",
        "crlf": "\r\n".join(lines) + "\r\n",
    }
    for name, content in variants.items():
        path = tmp_path / "ref.csv"
        if content is None:
            np.savetxt(path, rows, header=header.replace(",", " "), fmt="%.17g")
            assert path.read_text().startswith("# t x y")
        else:
            path.write_text(content, encoding="utf-8")
        code, out, err = run_script([*SIM, "--json"], tmp_path)
        assert code == 0, (name, err)
        assert json.loads(out)["metrics"] == want, name


# --------------------------------------------------------------- 6. honest warnings


def test_a_reference_too_fast_for_the_arm_warns_and_completes(tmp_path: Path) -> None:
    """The kinova example run ten times faster: K+FF follows it with joints at about 10x
    their speed limits (LQR with r = 0.01 lags behind instead, at 2.2x)."""
    kinova_folder(tmp_path, horizon=0.2)
    rows = np.loadtxt(tmp_path / "ref.csv", delimiter=",", skiprows=1)
    rows[:, 0] /= 10.0
    write_rows(tmp_path / "ref.csv", rows)
    code, out, err = run_script([*KIN, "--json", "--controller", "kff"], tmp_path)
    assert code == 0, err
    result = json.loads(out)
    speed = [w for w in result["warnings"] if w["kind"] == "speed"]
    assert len(speed) == 1
    w = speed[0]
    assert w["joint"].startswith("j2s6s200_joint_") and w["value"] > 3 * w["limit"]
    assert err.splitlines() == [f"dqlqr: warning: {w['message']}"]
    assert re.match(r"t = \d\.\d{3} s: joint j2s6s200_joint_\d runs at", w["message"])
    # the same reference at its own pace does not warn
    kinova_folder(tmp_path, horizon=0.2)
    code, out, err = run_script([*KIN, "--json", "--controller", "kff"], tmp_path)
    assert code == 0 and err == "" and json.loads(out)["warnings"] == []


def test_a_reference_through_a_singularity_warns(tmp_path: Path) -> None:
    """A UR5 reference that stretches the elbow out straight (elbow angle 0 at t = 0.25 s)."""
    ur5 = dqlqr.load_robot("ur5")
    t = np.arange(51) * 0.01
    q = np.tile([0.0, -math.pi / 2, 0.5, -math.pi / 2, -math.pi / 2, 0.0], (t.size, 1))
    q[:, 2] = 0.5 - 2.0 * t
    poses = np.array([ur5.pose(qi) for qi in q])
    rows = np.column_stack([t, dq.translation(poses), poses[:, :4]])
    write_rows(tmp_path / "ref.csv", rows)
    q0 = [float(x) for x in q[0]]
    (tmp_path / "scenario.toml").write_text(
        f'[robot]\nname = "ur5"\nq0 = {q0}\n[time]\nhorizon = 0.5\n'
        '[trajectory]\nkind = "csv"\npath = "ref.csv"\n[controller]\nkind = "kff"\n'
    )
    code, out, err = run_script([*SIM, "--json"], tmp_path)
    assert code == 0, err
    singular = [w for w in json.loads(out)["warnings"] if w["kind"] == "singular"]
    assert len(singular) == 1 and singular[0]["value"] < 0.01
    assert abs(singular[0]["t"] - 0.25) < 0.03
    assert f"dqlqr: warning: {singular[0]['message']}" in err.splitlines()


# -------------------------------------------------------------------- 7. tracebacks


def test_a_file_too_large_for_the_disk_is_one_line(tmp_path: Path) -> None:
    """RLIMIT_FSIZE makes the kernel refuse the write (EFBIG), as a full disk does (ENOSPC)."""

    def small_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    code, out, err = run_script(
        ["simulate", "--horizon", "0.5", "--csv", "t.csv"], tmp_path, preexec_fn=small_files
    )
    assert code == 1, err
    assert out == ""
    assert err.splitlines() == [
        "dqlqr: error: --csv t.csv: cannot write the file: File too large (errno 27, EFBIG)"
    ]
    assert listing(tmp_path) == []


def test_a_run_that_cannot_fit_in_memory_is_refused_with_the_estimate(tmp_path: Path) -> None:
    def little_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, 2 * 2**30))

    code, _, err = run_script(
        ["simulate", "--horizon", "3000", "--out", "t.npz"], tmp_path, preexec_fn=little_memory
    )
    assert code == 1, err
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert re.match(
        r"dqlqr: error: this run \(3000000 steps\) needs about \d+\.\d GiB of memory \(estimated "
        r"before starting\), but only \d+\.\d (GiB|MiB) is available; use a shorter horizon or "
        r"a coarser step$", lines[0]), lines[0]  # fmt: skip
    assert listing(tmp_path) == []


@pytest.mark.parametrize("controller", ["lqr", "k"])
def test_the_memory_estimate_covers_the_measured_peak(tmp_path: Path, controller: str) -> None:
    """Peak RSS of a 60 s run (60,000 steps) in a fresh process, against the estimate."""
    horizon = 60.0
    script = (
        "import resource, subprocess, sys; "
        f"subprocess.run([{DQLQR!r}, 'simulate', '--horizon', '{horizon}', '--controller', "
        f"'{controller}', '--quiet'], check=True, stdout=subprocess.DEVNULL); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)"
    )
    peak = int(subprocess.check_output([sys.executable, "-c", script], cwd=tmp_path, timeout=300))
    scn = dqlqr.load_scenario("paper").with_overrides(horizon=horizon, controller=controller)
    estimate = scn.memory_needed()
    assert peak <= estimate <= 2.5 * peak, (peak, estimate)


# ------------------------------------------------------------------------- 8. the viewer


def listening(pids: set[int]) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN owned by ``pids`` (the kernel's table)."""
    inodes: set[str] = set()
    for pid in pids:
        fd_dir = Path(f"/proc/{pid}/fd")
        for fd in fd_dir.iterdir() if fd_dir.exists() else []:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    found = []
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            cells = line.split()
            local, state, inode = cells[1], cells[3], cells[9]
            if state != "0A" or inode not in inodes:  # 0A: TCP_LISTEN
                continue
            addr, port = local.split(":")
            found.append((_address(addr, v6), int(port, 16)))
    return found


def _address(hex_addr: str, v6: bool) -> str:
    import ipaddress

    raw = bytes.fromhex(hex_addr)
    if not v6:
        return str(ipaddress.IPv4Address(raw[::-1]))
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return str(ipaddress.IPv6Address(words))


def process_tree(root: int) -> set[int]:
    pids = {root}
    changed = True
    while changed:
        changed = False
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            pid, ppid = int(stat.parent.name), int(fields[1])
            if ppid in pids and pid not in pids:
                pids.add(pid)
                changed = True
    return pids


def serve_and_list(args: list[str], cwd: Path) -> tuple[list[tuple[str, int]], str, str]:
    """Start ``dqlqr view``, wait for its URL, read the socket table, Ctrl-C.

    Returns (listening sockets, the URL line, stderr)."""
    assert DQLQR is not None
    proc = subprocess.Popen(
        [DQLQR, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    try:
        line = ""
        deadline = time.monotonic() + 90
        while "meshcat: http" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
        assert "meshcat: http" in line, line
        sockets = listening(process_tree(proc.pid))
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    return sockets, line, err


def test_the_live_viewer_listens_on_loopback_only(tmp_path: Path) -> None:
    a_trace(tmp_path)
    sockets, url, err = serve_and_list(["view", "t.npz"], tmp_path)
    assert len(sockets) >= 2, sockets  # the web page and the ZeroMQ command socket
    assert all(addr == "127.0.0.1" for addr, _ in sockets), sockets
    assert "http://127.0.0.1:" in url and err == ""


def test_the_live_viewer_listens_wider_only_when_asked_and_warns(tmp_path: Path) -> None:
    a_trace(tmp_path)
    sockets, _, err = serve_and_list(["view", "t.npz", "--host", "0.0.0.0"], tmp_path)
    assert sockets and all(addr == "0.0.0.0" for addr, _ in sockets), sockets
    assert err.splitlines() == [
        "dqlqr: warning: --host 0.0.0.0: the viewer listens beyond this machine; anyone who "
        "can reach 0.0.0.0 can watch the run and send the scene commands"
    ]


# --------------------------------------------------------------------- 9. small things


def test_version() -> None:
    code, out, err = run_script(["--version"], ROOT)
    assert (code, out, err) == (0, f"dqlqr {dqlqr.__version__}\n", "")


def test_robots_describes_a_urdf(tmp_path: Path) -> None:
    code, out, err = run_script(["robots", "--urdf", str(KINOVA_URDF), "--json"], tmp_path)
    assert code == 0, err
    info = json.loads(out)
    assert (info["nq"], info["nv"]) == (9, 6)
    kinds = [j["type"] for j in info["joints"]]
    assert kinds == ["continuous", "revolute", "revolute", "continuous", "revolute", "continuous"]
    second = info["joints"][1]
    # the URDF's <limit lower="0.820304748437" upper="5.46288055874" velocity="0.628318530718"/>
    assert (second["lower"], second["upper"], second["velocity"]) == (
        0.820304748437, 5.46288055874, 0.628318530718)  # fmt: skip
    assert info["joints"][0]["lower"] is None  # continuous: no position limits
    assert KINOVA_FRAME in info["frames"] and "j2s6s200_link_base" not in info["frames"]
    code, text, _ = run_script(["robots", "--urdf", str(KINOVA_URDF)], tmp_path)
    assert code == 0 and "j2s6s200_joint_1" in text and "continuous" in text
    assert "q0: 6 joint angles, or 9 coordinates" in text


def test_the_readme_python_snippet_runs_verbatim(tmp_path: Path) -> None:
    block = README.read_text().split("## Python API")[1].split("```python\n")[1].split("```")[0]
    out = subprocess.run(
        [sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300,
        check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr


def test_the_readme_ur5_example_runs_as_shown(tmp_path: Path) -> None:
    """examples/ur5: the command in its scenario writes ref.csv; the run prints the tutorial's."""
    folder = tmp_path / "ur5"
    shutil.copytree(EXAMPLES / "ur5", folder, ignore=shutil.ignore_patterns("ref.csv"))
    shutil.copy(EXAMPLES / "make_references.py", tmp_path)
    script = tmp_path / "make_references.py"
    subprocess.run([sys.executable, str(script), "ur5"], check=True, capture_output=True)
    assert (folder / "ref.csv").read_bytes() == (EXAMPLES / "ur5" / "ref.csv").read_bytes()
    code, out, err = run_script(["simulate", "ur5.toml"], folder)
    assert code == 0, err
    tutorial = (ERRORS.parents[1] / "tutorials" / "own-arm.md").read_text()
    shown = tutorial.split("$ dqlqr simulate ur5.toml\n")[1].split("```")[0]
    assert out.startswith(shown), (out, shown)


def test_the_kinova_example_runs(tmp_path: Path) -> None:
    code, out, err = run_script(["simulate", "kinova.toml", "--json"], EXAMPLES / "kinova")
    assert code == 0 and err == "", err
    result = json.loads(out)
    assert result["robot"] == "kinova" and result["steps"] == 2000
    assert result["metrics"]["error_after_1_5s"] < 0.05 and result["warnings"] == []
    # the shipped reference is what the script writes
    sys.path.insert(0, str(EXAMPLES))
    try:
        import make_references
    finally:
        sys.path.remove(str(EXAMPLES))
    make_references.EXAMPLES["kinova"] = (
        *make_references.EXAMPLES["kinova"][:6], tmp_path / "ref.csv")  # fmt: skip
    written = make_references.write("kinova")
    assert written.read_bytes() == (EXAMPLES / "kinova" / "ref.csv").read_bytes()


def test_short_reprs_and_the_public_api() -> None:
    robot = dqlqr.load_robot("ur5")
    scn = dqlqr.load_scenario("paper")
    arm = dqlqr.load_robot(urdf=KINOVA_URDF, frame=KINOVA_FRAME)
    kinova = dqlqr.load_scenario(EXAMPLES / "kinova" / "kinova.toml")
    for obj in (robot, scn, arm, kinova):
        text = repr(obj)
        assert len(text) < 160 and "\n" not in text, text
    assert repr(arm) == (
        "Robot('kinova', urdf='kinova.urdf', frame='j2s6s200_end_effector', nv=6, nq=9)"
    )
    assert repr(scn) == (
        "Scenario('paper': robot 'comau_smart_six', paper reference, lqr r=0.001 solver=euler, "
        "3000 steps of 0.001 s)"
    )
    listed = dir(dqlqr)
    for name in dqlqr.__all__:
        assert name in listed
    assert "simulate_many" in listed and "load_scenario" in listed and "Trajectory" in listed


def test_simulate_with_a_schedule_reports_its_solver(tmp_path: Path) -> None:
    assert run_script(["plan", "--horizon", "0.2", "--solver", "rk4", "-o", "s.npz"],
                      tmp_path)[0] == 0  # fmt: skip
    code, out, err = run_script(
        ["simulate", "--horizon", "0.2", "--schedule", "s.npz", "--json"], tmp_path
    )
    assert code == 0, err
    assert json.loads(out)["solver"] == "rk4"


def test_built_in_names_ignore_case(tmp_path: Path) -> None:
    (tmp_path / "scenario.toml").write_text(
        '[robot]\nname = "COMAU_Smart_Six"\n[time]\nhorizon = 0.05\n'
    )
    code, out, err = run_script([*SIM, "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["robot"] == "comau_smart_six"
    code, out, err = run_script(["simulate", "PAPER", "--horizon", "0.05", "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["scenario"] == "paper"
    code, _, err = run_script(["simulate", "papr"], tmp_path)
    assert code == 2 and "(did you mean 'paper'?)" in err


def test_view_finds_a_moved_urdf_with_package_dir(tmp_path: Path) -> None:
    arm = tmp_path / "arm"
    arm.mkdir()
    kinova_folder(arm, horizon=0.05)
    assert run_script([*KIN, "--out", "../t.npz"], arm)[0] == 0
    moved = tmp_path / "moved"
    arm.rename(moved)
    code, _, err = run_script(["view", "t.npz", "--html", "p.html"], tmp_path)
    assert code == 2
    assert "the robot's URDF file is not there any more" in err and "--package-dir" in err
    code, _, err = run_script(
        ["view", "t.npz", "--html", "p.html", "--package-dir", "moved"], tmp_path
    )
    assert code == 0, err
    assert (tmp_path / "p.html").read_text().lstrip().startswith("<!DOCTYPE html>")


def test_the_memory_available_is_the_kernels_and_a_run_beyond_it_is_refused() -> None:
    from dqlqr import memory

    meminfo = Path("/proc/meminfo").read_text()
    kernel = int(re.search(r"^MemAvailable:\s+(\d+) kB", meminfo, flags=re.M)[1]) * 1024
    free = memory.available_bytes()
    assert free is not None and free <= kernel * 1.05  # MemAvailable moves between the reads
    with pytest.raises(dqlqr.errors.RunError, match=r"needs about .* of memory \(estimated"):
        memory.check_fits(2 * kernel, "this run")
    memory.check_fits(2**20, "this run")  # 1 MiB fits
    # the estimate grows linearly in the steps: twice the steps, twice the per-step part
    one, two = memory.run_bytes(10_000, 6, 6, lqr=True), memory.run_bytes(20_001, 6, 6, lqr=True)
    fixed = memory.BASELINE + memory.FORESTS
    assert two - fixed == pytest.approx(2 * (one - fixed), abs=2)
