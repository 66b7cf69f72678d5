"""A new user's first hour, round two (issue 24): one test per class of trouble, each through
the installed ``dqlqr`` script in a subprocess, on arms and files other than the issue's."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from cli_runner import run_cli
from test_cli import run_script

UR10_START = [0.3, -1.2, 1.5, -1.9, -1.5, 0.2]


# ----------------------------------------------- class 1: a sweep runs the scenario it is given


def test_a_sweep_runs_every_table_of_its_scenario(tmp_path: Path) -> None:
    """A UR10 on the dynamic plant with joint limits, a posture term and a drifting base:
    each row of a sweep over the plant's latency and bandwidth is ``dqlqr simulate`` of the
    same scenario with those values, and carries every number that run reports."""
    (tmp_path / "ur10.toml").write_text(
        f'[robot]\nname = "ur10"\nq0 = {UR10_START}\n[time]\nhorizon = 0.05\n'
        "[limits]\nvelocity_scale = 0.5\n[posture]\ngain = 2.0\n"
        "[disturbance]\nlinear = [0.02, 0.0, 0.0]\nmodelled = false\n"
        '[plant]\nkind = "dynamic"\nnoise = 0.002\nseed = 4\n'
    )
    code, out, err = run_script(
        ["sweep", "ur10.toml", "--over", "plant.latency=0,2", "--over", "plant.bandwidth=150,30",
         "-o", "rows.csv", "--workers", "1", "--json"],
        tmp_path,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(out)["ok"] == 4
    with (tmp_path / "rows.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    errors = {float(r["error"]) for r in rows}
    assert len(errors) == 4, "the plant's keys change the run"
    for row in (rows[0], rows[3]):
        code, out, err = run_script(
            ["simulate", "ur10.toml", "--latency", row["plant.latency"],
             "--bandwidth", row["plant.bandwidth"], "--json"],
            tmp_path,
        )  # fmt: skip
        assert code == 0, err
        alone = json.loads(out)
        numbers = {
            **alone["metrics"],
            "cost": alone["cost"],
            **{f"limits.{k}": v for k, v in alone["limits"].items() if type(v) in (int, float)},
        }
        assert "torque" in numbers and "limits.velocity_limited_steps" in numbers
        assert set(numbers) <= set(row), set(numbers) - set(row)
        for name, value in numbers.items():
            assert float(row[name]) == pytest.approx(value, rel=1e-9, abs=1e-12), name


# ------------------------------------------------- class 2: every gain is checked against the step

XARM_START = [0.0, -0.3, 0.0, 0.6, 0.0, 0.9, 0.0]


def test_gains_the_step_cannot_follow_are_refused_by_their_key(tmp_path: Path) -> None:
    """An xArm 7's posture gain and a UR3's K gain: ``step * gain < 2`` or exit 2 naming the
    table and key, the bound and the largest gain allowed; a gain just inside runs."""
    xarm = f'[robot]\nname = "xarm7"\nq0 = {XARM_START}\n[time]\nhorizon = 0.02\n'
    (tmp_path / "xarm.toml").write_text(xarm + "[posture]\ngain = 2100\n")
    code, out, err = run_script(["simulate", "xarm.toml"], tmp_path)
    assert (code, out) == (2, "")
    assert err.startswith("dqlqr: error: xarm.toml: [posture] gain: 2100 1/s cannot be")
    assert "step * gain < 2" in err and "below 2000 1/s" in err
    # the same gain at a step it can follow: --step, as the message says
    code, out, err = run_script(["simulate", "xarm.toml", "--step", "0.0005", "--json"], tmp_path)
    assert code == 0, err
    # a sweep refuses the value before any run, naming it
    (tmp_path / "ok.toml").write_text(xarm + "[posture]\ngain = 1900\n")
    code, out, err = run_script(
        ["sweep", "ok.toml", "--over", "posture.gain=1900,4000", "-o", "r.csv", "--workers", "1"],
        tmp_path,
    )
    assert (code, out) == (2, "") and not (tmp_path / "r.csv").exists()
    assert err.startswith("dqlqr: error: posture.gain = 4000: ok.toml: [posture] gain: 4000 1/s")
    ur3 = '[robot]\nname = "ur3"\nq0 = [0.2, -1.4, 1.6, -1.7, -1.6, 0.3]\n[time]\nstep = 0.004\n'
    (tmp_path / "ur3.toml").write_text(ur3 + '[controller]\nkind = "kff"\nk = 500\n')
    code, out, err = run_script(["simulate", "ur3.toml"], tmp_path)
    assert (code, out) == (2, "")
    assert err.startswith("dqlqr: error: ur3.toml: [controller] k: 500 1/s cannot be followed")
    assert "expected k below 500" in err
    code, out, err = run_script(
        ["simulate", "ur3.toml", "--k", "499", "--horizon", "0.02"], tmp_path
    )
    assert code == 0, err


# --------------------------------------------------- class 3: values read the same way everywhere

COMAU = '[robot]\nname = "comau_smart_six"\n[time]\nhorizon = 0.02\n'
UR3 = '[robot]\nname = "ur3"\nq0 = [0.2, -1.4, 1.6, -1.7, -1.6, 0.3]\n[time]\nhorizon = 0.02\n'


def test_values_read_the_same_in_files_options_and_sweeps(tmp_path: Path) -> None:
    """Seeds below 0 (file, option) are exit 2; a flat array after ``--over`` is one value;
    choice keys read in any case; messages name the options typed, and the step for a grid
    too fine."""
    (tmp_path / "ur3.toml").write_text(UR3 + '[plant]\nkind = "Dynamic"\nseed = -4\n')
    code, out, err = run_script(["simulate", "ur3.toml"], tmp_path)
    assert (code, out) == (2, "")
    assert (
        err
        == "dqlqr: error: ur3.toml: [plant] seed: expected a whole number >= 0 (a seed), got -4\n"
    )
    (tmp_path / "ur3.toml").write_text(UR3 + '[plant]\nkind = "Dynamic"\n')
    code, out, err = run_script(
        ["simulate", "ur3.toml", "--seed", "-2", "--noise", "0.01"], tmp_path
    )
    assert (code, out) == (2, "") and err.startswith(
        "dqlqr: error: --seed: expected a whole number >= 0"
    )
    # choices in any case: the same run as in lower case
    (tmp_path / "upper.toml").write_text(
        COMAU + '[controller]\nkind = "KFF"\nfeedforward = "Desired"\n'
    )
    (tmp_path / "lower.toml").write_text(
        COMAU + '[controller]\nkind = "kff"\nfeedforward = "desired"\n'
    )
    runs = [
        run_script(["simulate", name, "--json"], tmp_path) for name in ("upper.toml", "lower.toml")
    ]
    assert [r[0] for r in runs] == [0, 0], runs
    upper, lower = (json.loads(r[1]) for r in runs)
    assert upper["controller"] == "kff" and upper["metrics"] == lower["metrics"]
    code, out, err = run_cli(
        ["simulate", "lower.toml", "--controller", "LQR", "--solver", "RK4", "--json"], tmp_path
    )
    assert code == 0, err
    assert json.loads(out)["controller"] == "lqr" and json.loads(out)["solver"] == "rk4"
    # --over: a flat array is one value, an array of arrays one value each
    q = "[0.0, 0.0, -1.5, 0.0, 1.5, 0.0]"
    for run, spec, rows in (
        (run_script, q, 1),
        (run_cli, f"[{q}, {q.replace('0.0', '0.1', 1)}]", 2),
    ):
        code, out, err = run(
            ["sweep", "lower.toml", "--over", f"robot.q0={spec}", "-o", "q.csv", "--overwrite",
             "--workers", "1", "--json"],
            tmp_path,
        )  # fmt: skip
        assert code == 0, err
        assert json.loads(out)["runs"] == rows
    # the options as typed
    for args, start in (
        (["--batch-size", "0"], "dqlqr: error: --batch-size: expected a whole number >= 1"),
        (["--starts", "-1"], "dqlqr: error: --starts: expected a whole number >= 0"),
        (["--starts", "2", "--spread", "-1"], "dqlqr: error: --spread: expected an angle > 0"),
        ([], "dqlqr: error: --out q.csv: exists, a results file of a different sweep; remove it, "
             "choose another -o, or pass --overwrite to start again\n"),
    ):  # fmt: skip
        run = run_script if not args else run_cli  # in this process but for one
        code, out, err = run(
            ["sweep", "lower.toml", "--over", "weights.r=0.1", "-o", "q.csv", "--workers", "1",
             *args],
            tmp_path,
        )  # fmt: skip
        assert (code, out) == (2, "") and err.startswith(start), err
        assert "=True" not in err and "_size" not in err
    code, out, err = run_script(
        ["simulate", "lower.toml", "--step", "1e-9", "--horizon", "0.1"], tmp_path
    )
    assert (code, out) == (2, "") and err.startswith(
        "dqlqr: error: --step: 1e-09 s makes 1e+08 steps"
    )
    code, out, err = run_cli(["reproduce", "--step", "1e-9"], tmp_path)
    assert (code, out) == (2, "") and err.startswith("dqlqr: error: --step: 1e-09 s makes")


# ------------------------------------------------------------------- class 7: pipes


@pytest.mark.parametrize(
    "args",
    [
        ["robots", "--json"],
        ["simulate", "short.toml", "--controller", "kff"],
        ["sweep", "short.toml", "--over", "weights.r=0.1,0.01", "-o", "r.csv", "--workers", "1"],
    ],
)
def test_a_closed_stdout_ends_the_command_quietly(tmp_path: Path, args: list[str]) -> None:
    """Whatever the command, a reader that has gone (``| head -1``) ends it with the status of
    a command killed by SIGPIPE (141, as ``yes | head -1``) and nothing on stderr."""
    import subprocess

    from test_cli import DQLQR

    assert DQLQR is not None
    (tmp_path / "short.toml").write_text(COMAU)
    proc = subprocess.Popen(
        [DQLQR, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert proc.stdout is not None
    proc.stdout.close()  # the reader has gone before the first line
    _, err = proc.communicate(timeout=120)
    assert (proc.returncode, err.decode()) == (141, "")


# ------------------------------------------------------- class 4: units a file probably got wrong


def test_reference_files_in_other_units_warn_and_rounded_quaternions_are_normalised(
    tmp_path: Path,
) -> None:
    """A UR3 on a wobble about its start pose: times in milliseconds and positions in
    millimetres each warn, naming the likely unit; quaternions rounded to 4 decimals run (the
    same run as the exact file's, to the rounding) with one warning; off by more is refused."""
    import numpy as np

    import dqlqr
    from reference_motion import samples, wobble, write_csv

    start = [0.2, -1.4, 1.6, -1.7, -1.6, 0.3]
    h = dqlqr.load_robot("ur3").pose(np.array(start))
    cols = samples(wobble(h[:4], dqlqr.dualquat.translation(h), radius=0.03), 0.3)
    variants = {
        "exact": cols,
        "ms": {**cols, "t": cols["t"] * 1000},
        "mm": {**cols, **{k: cols[k] * 1000 for k in "xyz"}},
        "rounded": {k: np.round(v, 4) if k.startswith("q") else v for k, v in cols.items()},
        "off": {**cols, **{k: cols[k] * 1.003 for k in ("qw", "qx", "qy", "qz")}},
    }
    for name, c in variants.items():
        write_csv(tmp_path / f"{name}.csv", c)
        (tmp_path / f"{name}.toml").write_text(
            f'[robot]\nname = "ur3"\nq0 = {start}\n[time]\nhorizon = 0.3\n'
            f'[trajectory]\nkind = "csv"\npath = "{name}.csv"\n'
        )
    runs = {  # through the script for one, in this process for the others
        name: (run_script if name == "rounded" else run_cli)(
            ["simulate", f"{name}.toml", "--json"], tmp_path
        )
        for name in ("exact", "ms", "mm", "rounded")
    }
    assert all(code == 0 for code, _, _ in runs.values()), runs
    kinds = {
        name: [w["kind"] for w in json.loads(out)["warnings"]] for name, (_, out, _) in runs.items()
    }
    assert kinds["exact"] == [] and kinds["rounded"] == ["renormalised"]
    assert kinds["ms"][0] == "time_unit" and kinds["mm"][0] == "position_unit"
    err = {name: e for name, (_, _, e) in runs.items()}
    assert (
        "ms.csv: the times run to 300 s, samples 1 s apart, against a horizon of 0.3 s: if "
        "they are in milliseconds, divide them by 1000 (dqlqr reads seconds)" in err["ms"]
    )
    assert "if they are in millimetres, divide them by 1000 (dqlqr reads metres)" in err["mm"]
    assert err["rounded"].count("normalised") == 1 and "more than 1e-06" in err["rounded"]
    exact, rounded = (json.loads(runs[n][1])["metrics"] for n in ("exact", "rounded"))
    assert rounded["error"] == pytest.approx(exact["error"], rel=2e-3)
    code, out, err_off = run_cli(["simulate", "off.toml"], tmp_path)
    assert (code, out) == (2, "")
    assert "expected a unit quaternion (norm within 0.001 of 1" in err_off


# ---------------------------------------------------------------------- class 6: honest headers


def test_headers_say_what_was_run_and_compared(tmp_path: Path) -> None:
    """``optimality`` of a joint-limited COMAU says that the optimum is of the kinematic,
    unconstrained problem and that the run had limits; ``simulate``'s header of a UR3 on the
    dynamic plant gives its latency, noise and bandwidth, ``--json`` its posture, and the
    limits line counts of how many steps; a sweep's frontier draws Table I only beside the
    paper's own runs."""
    from dqlqr.studies.sweep import sweep
    from dqlqr.viz.frontier import plot_frontier

    (tmp_path / "limited.toml").write_text(COMAU + "[limits]\nvelocity = [0.005, 1, 1, 1, 1, 1]\n")
    code, out, err = run_script(["optimality", "limited.toml"], tmp_path)
    assert code == 0, err
    assert (
        "the optimum is of the kinematic, unconstrained problem (qdot as controls, no "
        "limits, no plant)\n" in out
    )
    assert "the run had joint limits, which the optimum has not" in out
    code, out, err = run_cli(["optimality", "limited.toml", "--json"], tmp_path)
    assert json.loads(out)["compared"]["run_only"] == ["joint limits"]
    (tmp_path / "ur3.toml").write_text(
        UR3 + "[posture]\ngain = 3.0\n[limits]\nvelocity_scale = 0.5\n"
        '[plant]\nkind = "dynamic"\nlatency = 2\nnoise = 0.001\nbandwidth = 150.0\n'
    )
    code, out, err = run_script(["simulate", "ur3.toml"], tmp_path)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[1].startswith("  plant: dynamic (step 0.0001 s, ")
    assert "bandwidth 150.0 rad/s" in lines[1] and "latency 2 periods, noise 0.001 rad" in lines[1]
    assert lines[2] == "  posture: gain 3 1/s towards q_home"
    (limits_line,) = (line for line in out.splitlines() if line.startswith("  joint limits"))
    assert re.search(r"position row on \d+ of 20, an acceleration row on \d+ of 20$", limits_line)
    code, out, err = run_cli(["simulate", "ur3.toml", "--json"], tmp_path)
    assert json.loads(out)["posture"]["gain"] == 3.0

    # Table I's stars: beside the paper's runs, not beside runs of another horizon
    def stars(over: dict) -> bool:
        fig = plot_frontier(sweep("paper", over=over))
        return "paper, Table I" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]

    assert stars({"weights.r": [0.1, 0.001]}) is True
    assert stars({"weights.r": [0.1, 0.001], "time.horizon": [0.5]}) is False


# ---------------------------------------------------------------- class 8: other arms, other starts


def test_the_papers_reference_on_another_arm_and_random_starts_of_continuous_joints(
    tmp_path: Path,
) -> None:
    """``simulate paper --robot ur10`` starts the UR10 at its home with the paper's reference
    placed at its pose there, as ``[trajectory] at = "start"`` does in a file; a sweep with
    random starts of the Kinova (three continuous joints) draws their angles."""
    import shutil

    import numpy as np

    import dqlqr
    from dqlqr.loop import Trace
    from dqlqr.studies.sweep import start_configurations

    code, out, err = run_script(
        ["simulate", "paper", "--robot", "ur10", "--horizon", "1", "--json", "--out", "t.npz"],
        tmp_path,
    )
    assert code == 0, err
    trace = Trace.load(tmp_path / "t.npz")
    ur10 = dqlqr.load_robot("ur10")
    home = np.array(dqlqr.robot.BUILTINS["ur10"].home)
    np.testing.assert_allclose(trace.q[0], home, atol=0)
    h0 = ur10.pose(home)
    np.testing.assert_allclose(trace.h_d[0] * np.sign(trace.h_d[0] @ h0), h0, atol=1e-12)
    flag = json.loads(out)
    assert np.linalg.norm(trace.e[0]) < 1e-12  # it starts on the reference ...
    assert flag["robot"] == "ur10" and flag["metrics"]["final_error"] < 0.1  # ... and stays near
    (tmp_path / "ur10.toml").write_text(
        '[robot]\nname = "ur10"\n[time]\nhorizon = 1.0\n[trajectory]\nat = "start"\n'
    )
    code, out, err = run_cli(["simulate", "ur10.toml", "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["metrics"] == flag["metrics"]
    # the Kinova's random starts: angles within the spread, as (cos, sin) pairs
    for name in ("kinova.urdf", "kinova.toml", "ref.csv"):
        shutil.copy(Path(__file__).parents[1] / "examples" / "kinova" / name, tmp_path / name)
    text = (tmp_path / "kinova.toml").read_text().replace("horizon = 2.0", "horizon = 0.05")
    (tmp_path / "kinova.toml").write_text(text)
    code, out, err = run_script(
        ["sweep", "kinova.toml", "--starts", "3", "--spread", "0.2", "-o", "k.csv",
         "--workers", "1", "--json"],
        tmp_path,
    )  # fmt: skip
    assert code == 0, err
    assert (json.loads(out)["runs"], json.loads(out)["ok"]) == (4, 4)
    scn = dqlqr.load_scenario(tmp_path / "kinova.toml")
    q = start_configurations(scn, 3, 0.2, 0)
    angles = np.array([scn.robot.angles(qi) for qi in q])
    assert q.shape == (4, 9) and np.abs(angles - angles[0]).max() <= 0.2 + 1e-12
    assert np.abs(angles[1:] - angles[0]).max() > 0.05  # they do move
    pairs = q[:, [0, 1]]  # joint 1 is continuous: cos, sin
    np.testing.assert_allclose(np.hypot(pairs[:, 0], pairs[:, 1]), 1.0, atol=1e-12)


# ------------------------------------------------------------- class 5: playback shows the arm


def test_playback_shows_the_arm_its_meshes_and_the_floor_in_view(tmp_path: Path) -> None:
    """A UR3 on the dynamic plant with noise is played from the arm's joints (``q_true``), the
    measurement on request; a URDF whose meshes are in the installed example-robot-data finds
    them, one whose package is nowhere says so; the grid lies in the floor under the base, and
    the camera sees every link of the arm."""
    import numpy as np
    import pinocchio as pin

    import dqlqr
    from dqlqr.loop import Trace
    from dqlqr.viz import playback
    from test_playback import clips, recording_visualizer

    (tmp_path / "ur3.toml").write_text(UR3 + '[plant]\nkind = "dynamic"\nnoise = 0.02\n')
    code, _, err = run_script(["simulate", "ur3.toml", "--out", "t.npz"], tmp_path)
    assert code == 0, err
    for args in (["--html", "arm.html"], ["--measured", "--html", "measured.html"]):
        code, _, err = run_script(["view", "t.npz", *args], tmp_path)
        assert code == 0 and "warning" not in err, err
    assert (tmp_path / "arm.html").read_bytes() != (tmp_path / "measured.html").read_bytes()
    trace = Trace.load(tmp_path / "t.npz")
    robot = dqlqr.load_robot("ur3")
    for measured, q in ((False, trace.records["q_true"]), (True, trace.q)):
        vis, window = recording_visualizer()
        scene = playback.build_scene(vis, robot, trace, measured=measured)
        idx = np.searchsorted(trace.t, scene.times + trace.t[0] - 1e-9)
        tool = clips(window)[f"/meshcat/{playback.ACTUAL_FRAME_NODE}"]
        drawn = np.array([k["value"] for k in tool[".position"]])
        want = [dqlqr.dualquat.translation(robot.pose(q[k])) for k in idx]
        np.testing.assert_allclose(drawn, want, atol=1e-9)
    assert np.abs(trace.records["q_true"] - trace.q).max() > 0.01  # the two differ
    # the floor: meshcat's grid (a GridHelper, normal y) turned so that its normal is z
    grid = [c for c in window.commands if c["type"] == "set_transform" and c["path"] == "/Grid"]
    R = np.array(grid[-1]["matrix"]).reshape(4, 4).T[:3, :3]
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # every link origin of the xArm 7 (with meshes) over the motion inside the camera's view
    xarm = dqlqr.load_robot("xarm7")
    xtrace = types_trace(xarm)
    vis, window = recording_visualizer()
    scene = playback.build_scene(vis, xarm, xtrace)
    (camera,) = [
        c
        for c in window.commands
        if c["type"] == "set_property" and c["path"] == "/Cameras/default/rotated/<object>"
    ]
    x, z, minus_y = camera["value"]
    eye = np.array([x, -minus_y, z])
    data = xarm.model.createData()
    vdata = pin.GeometryData(xarm.visual_model)
    half = np.radians(75.0 / 2)
    for qk in xtrace.q[::10]:
        pin.forwardKinematics(xarm.model, data, qk)
        pin.updateGeometryPlacements(xarm.model, data, xarm.visual_model, vdata)
        for m in vdata.oMg:
            p = np.asarray(m.translation) - scene.center - eye
            angle = np.arccos(p @ -eye / np.linalg.norm(p) / np.linalg.norm(eye))
            assert angle < half * 0.9, angle
    # meshes in the installed example-robot-data, found without --package-dir
    import example_robot_data as erd

    src = (
        Path(erd.getModelPath("ur_description/urdf/ur5_robot.urdf"))
        / "ur_description/urdf/ur5_robot.urdf"
    )
    (tmp_path / "ur5.urdf").write_text(src.read_text())
    (tmp_path / "lost.urdf").write_text(
        src.read_text().replace("package://example-robot-data/", "package://lost-package/")
    )
    for name in ("ur5", "lost"):
        (tmp_path / f"{name}.toml").write_text(
            f'[robot]\nurdf = "{name}.urdf"\nframe = "tool0"\n'
            "q0 = [0.2, -1.4, 1.6, -1.7, -1.6, 0.3]\n[time]\nhorizon = 0.02\n"
        )
    code, _, err = run_script(["simulate", "ur5.toml", "--html", "ur5.html"], tmp_path)
    assert code == 0 and "meshes were not found" not in err, err
    assert (tmp_path / "ur5.html").stat().st_size > 1_000_000  # the meshes are in the page
    code, _, err = run_cli(["simulate", "lost.toml", "--html", "lost.html"], tmp_path)
    assert code == 0
    assert "dqlqr: warning: lost.urdf: its meshes were not found" in err
    assert "give their package's folder with --package-dir; the arm is drawn as joint frames" in err


def types_trace(robot):
    """A trace-like swing of every joint by up to 1 rad about the arm's home, 1 s at 10 ms."""
    import types

    import numpy as np

    t = np.arange(101) * 0.01
    q = np.array(robot.home) + np.sin(np.pi * t)[:, None] * np.linspace(1.0, 0.4, robot.nq)
    h = np.array([robot.pose(x) for x in q])
    return types.SimpleNamespace(t=t, q=q, h=h, h_d=h, meta={"robot": robot.spec()})
