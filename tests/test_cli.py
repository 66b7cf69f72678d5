"""The command line: plan, simulate, view (and the contract of robots/reproduce's siblings).

Every bad input runs twice: in-process through ``typer.testing.CliRunner`` and through the
installed ``dqlqr`` script in a subprocess. Each must exit 2 with one line on stderr naming
the file, the field and what was expected, print nothing on stdout, and leave no file behind.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pty
import re
import select
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli_runner import run_cli
from dqlqr.loop import Trace
from dqlqr.scenario import load_scenario
from dqlqr.trajectory import PaperTrajectory
from dqlqr_cli.app import app
from reference_motion import (
    UR5_HORIZON,
    samples,
    ur5_motion,
    ur5_scenario,
    with_row_defect,
    write_csv,
    write_npz,
)

DQLQR = shutil.which("dqlqr")
KINOVA_URDF = Path(__file__).resolve().parents[1] / "examples" / "kinova" / "kinova.urdf"
README = Path(__file__).resolve().parents[1] / "README.md"
#: The catalogue of error messages (docs/reference/errors.md, between <!-- errors --> markers).
ERRORS = Path(__file__).resolve().parents[1] / "docs" / "reference" / "errors.md"
COMAU = '[robot]\nname = "comau_smart_six"\n[time]\nhorizon = 0.2\n'
UR5 = '[robot]\nname = "ur5"\n[time]\nhorizon = 0.02\nstep = 0.01\n'


def run_runner(args: list[str], cwd: Path) -> tuple[int, str, str]:
    return run_cli(args, cwd)


def run_script(
    args: list[str],
    cwd: Path,
    timeout: float = 120,
    preexec_fn: Callable[[], None] | None = None,
) -> tuple[int, str, str]:
    """``dqlqr ARGS`` through the installed script, in ``cwd``: ``(exit code, stdout, stderr)``;
    ``preexec_fn`` runs in the child before the script (a resource limit, say)."""
    assert DQLQR is not None, "the dqlqr script is not installed (pip install -e .)"
    out = subprocess.run(
        [DQLQR, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        preexec_fn=preexec_fn,
    )
    return out.returncode, out.stdout, out.stderr


RUN: dict[str, Callable[[list[str], Path], tuple[int, str, str]]] = {
    "runner": run_runner,
    "script": run_script,
}


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# ------------------------------------------------------------------------- the cases


def text(name: str, content: str | bytes) -> Callable[[Path], None]:
    def make(folder: Path) -> None:
        path = folder / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)

    return make


def steps(*makers: Callable[[Path], None]) -> Callable[[Path], None]:
    def make(folder: Path) -> None:
        for m in makers:
            m(folder)

    return make


def reference(
    edit: str = "", horizon: float = 0.2, name: str = "ref.csv"
) -> Callable[[Path], None]:
    """A CSV (or npz) of the paper's reference, with one defect."""

    def make(folder: Path) -> None:
        cols = with_row_defect(samples(PaperTrajectory(), horizon), edit)
        if edit == "nan":
            cols["z"][2] = np.inf
        path = folder / name
        if name.endswith(".npz"):
            write_npz(path, cols)
            if edit == "truncated":
                data = path.read_bytes()
                path.write_bytes(data[: len(data) // 2])
            return
        write_csv(path, cols)
        if edit == "missing":
            lines = path.read_text().splitlines()
            path.write_text("\n".join(",".join(x.split(",")[:7]) for x in lines) + "\n")

    return make


def csv_scenario(path: str = "ref.csv", kind: str = "csv") -> Callable[[Path], None]:
    return text("scenario.toml", COMAU + f'[trajectory]\nkind = "{kind}"\npath = "{path}"\n')


def schedule(name: str = "s.npz", edit: str = "", **overrides: float) -> Callable[[Path], None]:
    """A schedule of the paper for 0.2 s (with overrides), possibly damaged."""

    def make(folder: Path) -> None:
        scn = load_scenario("paper").with_overrides(horizon=0.2, **overrides)
        path = folder / name
        scn.plan().save(path)
        data = path.read_bytes()
        if edit == "truncated":
            path.write_bytes(data[: len(data) // 2])
        elif edit == "corrupted":
            path.write_bytes(data[:200] + b"\x00" * 4096 + data[4296:])

    return make


def trace(name: str = "t.npz", edit: str = "") -> Callable[[Path], None]:
    def make(folder: Path) -> None:
        path = folder / name
        load_scenario("paper").with_overrides(horizon=0.05).simulate().save(path)
        if edit == "truncated":
            data = path.read_bytes()
            path.write_bytes(data[: len(data) // 2])

    return make


def nothing(folder: Path) -> None:
    return None


@dataclass
class Case:
    id: str
    args: list[str]
    expect: list[str]
    setup: Callable[[Path], None] = nothing
    listed: bool = True  # one of the listed cases: also run through the script
    tags: list[str] = field(default_factory=list)


SIM = ["simulate", "scenario.toml"]
SHORT = ["--horizon", "0.2"]
CASES = [
    Case("missing file", ["simulate", "nope.toml"], ["nope.toml: scenario file not found"]),
    Case("unreadable file (a folder)", SIM, ["scenario.toml: is a folder, expected a scenario"],
         lambda f: (f / "scenario.toml").mkdir()),
    Case("unreadable file (not UTF-8)", SIM,
         ["scenario.toml: not a TOML text file (not UTF-8 at byte 0)"],
         text("scenario.toml", b"\xff\xfe[robot]\n")),
    Case("malformed TOML", SIM,
         ["scenario.toml: not valid TOML: Expected ']' at the end of a table declaration "
          "(at line 1, column 7)"], text("scenario.toml", "[robot\nname = 1\n")),
    Case("unknown key", SIM,
         ['scenario.toml: [weights] rr: unknown key, expected one of s, q, r, rate; did you mean '
          '"r"?'],
         text("scenario.toml", COMAU + "[weights]\nrr = 0.1\n")),
    Case("unknown table", SIM,
         ["scenario.toml: [weight]: unknown table", "did you mean [weights]?"],
         text("scenario.toml", COMAU + "[weight]\nr = 0.1\n"), listed=False),
    Case("wrong type", SIM,
         ['scenario.toml: [weights] r: expected a number > 0, an 8-vector or (t, value) knots, '
          'got "abc"'], text("scenario.toml", COMAU + '[weights]\nr = "abc"\n')),
    Case("wrong type (time)", SIM,
         ['scenario.toml: [time] step: expected a number of seconds > 0, got "1ms"'],
         text("scenario.toml", COMAU + 'step = "1ms"\n'), listed=False),
    Case("unknown robot", SIM,
         ["scenario.toml: [robot] name: unknown robot 'ur6'. Did you mean 'ur5'? Built-in "
          "robots: comau_smart_six, ur3, ur5, ur10, panda, xarm7"],
         text("scenario.toml", '[robot]\nname = "ur6"\n')),
    Case("unknown frame", SIM,
         ["scenario.toml: [robot] frame: frame 'tol' is not in robot 'comau_smart_six'. Did you "
          "mean 'tool'? Frames that exist: base_link, joint_1, link_1,", "tool_joint, tool"],
         text("scenario.toml", COMAU.replace("[time]", 'frame = "tol"\n[time]'))),
    Case("q0 of wrong length", SIM,
         ["scenario.toml: [robot] q0: expected 6 joint values (rad) for robot 'comau_smart_six', "
          "got 5 numbers"],
         text("scenario.toml", COMAU.replace("[time]", "q0 = [0, 0, 0, 0, 0]\n[time]"))),
    Case("q0 with NaN", SIM,
         ["scenario.toml: [robot] q0: expected 6 joint values (rad) for robot 'comau_smart_six', "
          "but entry 3 is NaN or infinity"],
         text("scenario.toml", COMAU.replace("[time]", "q0 = [0, 0, 0, nan, 0, 0]\n[time]"))),
    Case("q0 missing (no home)", SIM,
         ["scenario.toml: [robot] q0: missing; robot 'kinova' has no home configuration"],
         text("scenario.toml", f'[robot]\nurdf = "{KINOVA_URDF}"\nframe = '
              '"j2s6s200_end_effector"\n'), listed=False),
    Case("non-SPD R", SIM,
         ["scenario.toml: [weights] r: expected a symmetric positive definite matrix (R(t) > 0 "
          "in Eq. (6), e.g. r = 0.001), but its smallest eigenvalue is 0"],
         text("scenario.toml", COMAU + "[weights]\nr = [1, 1, 1, 1, 1, 1, 1, 0]\n")),
    Case("r = 0", SIM, ["scenario.toml: [weights] r: expected a number > 0, an 8-vector or "
                        "(t, value) knots, got 0"],
         text("scenario.toml", COMAU + "[weights]\nr = 0\n"), listed=False),
    Case("CSV with non-increasing t", SIM,
         ["scenario.toml: [trajectory] path: ref.csv: row 6, line 7: t = 0.004 s is not greater "
          "than the previous row's t = 0.004 s; expected strictly increasing times"],
         steps(reference("nonincreasing"), csv_scenario())),
    Case("CSV too short", SIM,
         ["scenario.toml: [trajectory] path: ref.csv: 3 rows, expected at least 4"],
         steps(reference("short"), csv_scenario())),
    Case("CSV with a non-unit quaternion", SIM,
         ["scenario.toml: [trajectory] path: ref.csv: row 10, line 11: quaternion [qw, qx, qy, "
          "qz] = [", "has norm 1.00", "expected a unit quaternion (norm within 0.001 of 1, as "
          "rounded values have it: those are normalised)"],
         steps(reference("nonunit"), csv_scenario())),
    Case("CSV with inf", SIM, ["ref.csv: row 3, line 4: x, y, z must be finite numbers"],
         steps(reference("nan"), csv_scenario()), listed=False),
    Case("CSV missing a column", SIM,
         ["ref.csv: missing column qz; expected the header t,x,y,z,qw,qx,qy,qz"],
         steps(reference("missing"), csv_scenario()), listed=False),
    Case("CSV shorter than the horizon", SIM,
         ["scenario.toml: [trajectory] path: ref.csv covers [0, 0.1] s, shorter than the horizon "
          "0.2 s ([time] horizon)"], steps(reference(horizon=0.1), csv_scenario()), listed=False),
    Case("truncated .npz reference", SIM,
         ["scenario.toml: [trajectory] path: ref.npz is not a valid .npz reference (corrupted or "
          "truncated?)"],
         steps(reference("truncated", name="ref.npz"), csv_scenario("ref.npz", "npz"))),
    Case("truncated schedule", ["simulate", *SHORT, "--schedule", "s.npz"],
         ["schedule file 's.npz' is not a valid .npz schedule (corrupted or truncated?)"],
         schedule(edit="truncated")),
    Case("corrupted schedule", ["simulate", *SHORT, "--schedule", "s.npz"],
         ["schedule file 's.npz' is not a valid .npz schedule (corrupted or truncated?)"],
         schedule(edit="corrupted")),
    Case("missing schedule", ["simulate", *SHORT, "--schedule", "s.npz"],
         ["schedule file 's.npz' does not exist"], listed=False),
    Case("schedule from another scenario (weights)",
         ["simulate", *SHORT, "--schedule", "s.npz"],
         ["--schedule s.npz: not planned for paper: weights differ: the schedule was planned "
          "with other weights S, Q(t), R(t); r: schedule 0.1, given 0.001"], schedule(r=0.1)),
    Case("schedule from another scenario (reference)", [*SIM, "--schedule", "s.npz"],
         ["--schedule s.npz: not planned for scenario.toml: reference differs: a schedule depends "
          "only on the reference samples", "amplitude: schedule 0.1, given 0.2"],
         steps(schedule(), text("scenario.toml", COMAU + "[trajectory]\namplitude = 0.2\n"))),
    Case("schedule from another scenario (horizon)", ["simulate", "--schedule", "s.npz"],
         ["--schedule s.npz: not planned for paper: horizon differs: the schedule has 0.2 s, "
          "asked for 3 s"], schedule(), listed=False),
    Case("schedule with the K controller",
         ["simulate", *SHORT, "--schedule", "s.npz", "--controller", "k"],
         ["--schedule s.npz: only the lqr controller plays a schedule, this run's controller is "
          "'k'"], schedule(), listed=False),
    Case("output folder does not exist (--out)", ["simulate", *SHORT, "--out", "nodir/t.npz"],
         ["--out nodir/t.npz: the output folder nodir does not exist"]),
    Case("output folder does not exist (one of several)",
         ["simulate", *SHORT, "--out", "t.npz", "--csv", "t.csv", "--plot", "nodir/f.png"],
         ["--plot nodir/f.png: the output folder nodir does not exist"]),
    Case("output folder does not exist (plan -o)", ["plan", *SHORT, "-o", "nodir/s.npz"],
         ["--out nodir/s.npz: the output folder nodir does not exist"]),
    Case("output folder does not exist (view --html)",
         ["view", "t.npz", "--html", "nodir/p.html"],
         ["--html nodir/p.html: the output folder nodir does not exist"], trace(), listed=False),
    Case("output is a folder", ["simulate", *SHORT, "--csv", "."],
         ["--csv .: is a folder, expected a file name"], listed=False),
    Case("two outputs, one file", ["simulate", *SHORT, "--out", "t.npz", "--csv", "t.csv"],
         ["--csv t.csv: --out writes the same file"],
         lambda f: (f / "t.csv").symlink_to("t.npz"), listed=False),
    Case("figure of unknown type", ["simulate", *SHORT, "--plot", "f.txt"],
         ["--plot f.txt: expected a file name ending in .png or .pdf or .svg, got .txt"],
         listed=False),
    Case("override --r", ["simulate", "--r", "-1"],
         ["--r: expected a number > 0 (R = r I8 > 0), got -1.0"], listed=False),
    Case("override --step", ["simulate", "--step", "0.0007"],
         ["--step: 0.0007 s does not divide the horizon 3 s"], listed=False),
    Case("override --controller", ["simulate", "--controller", "pid"],
         ["--controller: expected one of lqr, k, kff, got 'pid'"], listed=False),
    Case("override --solver", ["plan", "-o", "s.npz", "--solver", "rk45"],
         ["--solver: expected one of euler, rk4, lsoda, got 'rk45'"], listed=False),
    Case("override --horizon beyond the CSV", [*SIM, "--horizon", "0.5"],
         ["--horizon: the reference ref.csv covers [0, 0.2] s, shorter than the horizon 0.5 s"],
         steps(reference(), csv_scenario()), listed=False),
    Case("missing trace", ["view", "t.npz"], ["trace file 't.npz' does not exist"], listed=False),
    Case("truncated trace", ["view", "t.npz", "--html", "p.html"],
         ["trace file 't.npz' is not a valid .npz trace (corrupted or truncated?)"],
         trace(edit="truncated")),
    # an option the command would not read is refused, never ignored
    Case("--host without --view", ["simulate", *SHORT, "--host", "0.0.0.0"],
         ["--host: the live viewer's address; it goes with --view"], listed=False),
    Case("--host without --view (run)", ["run", *SHORT, "--host", "0.0.0.0"],
         ["--host: the live viewer's address; it goes with --view"], listed=False),
    Case("[live] velocity_limits not true or false", ["run", "scenario.toml"],
         ["scenario.toml: [live] velocity_limits: expected true (bound every command by the "
          "URDF's velocity limits) or false (send the commands as computed), got 0"],
         text("scenario.toml", COMAU + "[live]\nvelocity_limits = 0\n"), listed=False),
    Case("[live] mistyped key", ["run", "scenario.toml"],
         ["scenario.toml: [live] velocity_limit: unknown key, expected one of velocity_limits"],
         text("scenario.toml", COMAU + "[live]\nvelocity_limit = false\n"), listed=False),
    Case("unknown --wait", ["run", *SHORT, "--wait", "nap"],
         ["--wait: expected one of sleep, spin, hybrid, got 'nap'"], listed=False),
    Case("--wait-margin without the hybrid wait", ["run", *SHORT, "--wait", "spin",
         "--wait-margin", "0.001"],
         ["--wait-margin: the hybrid wait's margin; it goes with --wait hybrid"], listed=False),
    Case("live view options with --html",
         ["view", "t.npz", "--html", "p.html", "--port", "8000", "--open"],
         ["--open, --port: the live view's; --html writes the file and serves nothing"], trace(),
         listed=False),
    Case("--spread without --starts",
         ["sweep", "--over", "weights.r=0.1", "--spread", "0.2", "-o", "r.csv"],
         ["--spread: the random starts'; they go with --starts N (N > 0)"], listed=False),
    Case("--k with the lqr controller", ["simulate", *SHORT, "--k", "5"],
         ["--k 5: the gain of the k and kff controllers; this run's controller is lqr, whose "
          "gain comes from --r"], listed=False),
    Case("--solver with the k controller",
         ["run", *SHORT, "--controller", "k", "--solver", "rk4"],
         ["--solver rk4: the Riccati solver of the lqr controller's plan; this run's controller "
          "is k, which plans nothing"], listed=False),
    Case("--solver with a --schedule", ["simulate", *SHORT, "--schedule", "s.npz", "--solver",
                                        "RK4"],
         ["--solver rk4: the --schedule s.npz was planned with euler, and a schedule played is "
          "not planned again"], schedule(), listed=False),
    Case("plan a receding horizon", ["plan", "scenario.toml", "-o", "s.npz"],
         ["scenario.toml: [controller] window: a receding-horizon controller plans its own "
          "windows as it runs and plays no schedule"],
         text("scenario.toml", COMAU + "[controller]\nwindow = 0.1\n"), listed=False),
    Case("SRDF missing", SIM, ["scenario.toml: [collisions] srdf: nowhere.srdf: no such SRDF"],
         text("scenario.toml", UR5 + '[collisions]\nsrdf = "nowhere.srdf"\n'), listed=False),
    Case("SRDF naming a link the URDF lacks", SIM,
         ["scenario.toml: [collisions] srdf: bad.srdf: names links the robot does not have: "
          "not_a_link"],
         steps(text("scenario.toml", UR5 + '[collisions]\nsrdf = "bad.srdf"\n'),
               text("bad.srdf", '<robot name="ur5"><disable_collisions link1="base_link" '
                    'link2="not_a_link" reason="Never"/></robot>')), listed=False),
    Case("start inside the collision margin", SIM,
         ["scenario.toml: [collisions] margin: the arm starts 0.0198 m from obstacle "
          "'self-collision' (pair 'wrist_2_link/ee_link'), closer than its margin 0.05 m"],
         text("scenario.toml", UR5 + "[collisions]\nmargin = 0.05\n"), listed=False),
    Case("detection below the margin", SIM,
         ["scenario.toml: [collisions] detection: expected a distance >= the margin 0.01 m, "
          "got 0.005"],
         text("scenario.toml", UR5 + "[collisions]\ndetection = 0.005\n"), listed=False),
    Case("mesh obstacle that does not load", SIM,
         ["scenario.toml: [[obstacles]] 'fixture' path: junk.stl: coal cannot load this mesh"],
         steps(text("scenario.toml", UR5 + '[[obstacles]]\nname = "fixture"\nkind = "mesh"\n'
                    'path = "junk.stl"\n'), text("junk.stl", b"not a mesh\x00\x01")),
         listed=False),
    # the receding horizon's keys
    Case("window not whole steps", SIM,
         ["scenario.toml: [controller] window: expected a whole number of steps of 0.001 s ([time] "
          "step), got 0.0105"], text("scenario.toml", COMAU + "[controller]\nwindow = 0.0105\n"),
         listed=False),
    Case("replan without a window", SIM,
         ["scenario.toml: [controller] replan: only used with a window (add [controller] window "
          "= W)"], text("scenario.toml", COMAU + "[controller]\nreplan = 0.01\n"), listed=False),
    Case("replan longer than the window", SIM,
         ["scenario.toml: [controller] replan: 0.2 s is longer than the window 0.1 s; expected "
          "replan <= window"],
         text("scenario.toml", COMAU + "[controller]\nwindow = 0.1\nreplan = 0.2\n"),
         listed=False),
    Case("window with the k controller", SIM,
         ['scenario.toml: [controller] window: a receding horizon is an lqr controller, this one '
          'is kind = "k"'],
         text("scenario.toml", COMAU + '[controller]\nkind = "k"\nwindow = 0.1\n'), listed=False),
    Case("window with lsoda", SIM,
         ['scenario.toml: [controller] window: a receding horizon plans its windows with "euler" '
          'or "rk4", not "lsoda"'],
         text("scenario.toml", COMAU + '[controller]\nsolver = "lsoda"\nwindow = 0.1\n'),
         listed=False),
    # obstacles
    Case("obstacle of an unknown kind", SIM,
         ['scenario.toml: [[obstacles]] \'crate\' kind: expected one of "plane", "sphere", "box", '
          '"capsule", "cylinder", "mesh", got "cone"'],
         text("scenario.toml", COMAU + '[[obstacles]]\nname = "crate"\nkind = "cone"\n'
              'center = [1, 0, 0]\n'), listed=False),
    Case("obstacle key of another kind", SIM,
         ['scenario.toml: [[obstacles]] \'floor\' center: only used with kind = "sphere", "box", '
          '"capsule", "cylinder" or "mesh", this is kind = "plane"'],
         text("scenario.toml", COMAU + '[[obstacles]]\nname = "floor"\nkind = "plane"\n'
              'center = [0, 0, 0]\n'), listed=False),
    Case("obstacle without a kind", SIM,
         ['scenario.toml: [[obstacles]] 1 kind: missing; expected one of "plane", "sphere", "box", '
          '"capsule", "cylinder", "mesh"'],
         text("scenario.toml", COMAU + "[[obstacles]]\nradius = 0.1\n"), listed=False),
    Case("two obstacles of one name", SIM,
         ["scenario.toml: [[obstacles]] 'ball' name: two obstacles are named 'ball'; expected a "
          "name of its own for each (reports and messages name them)"],
         text("scenario.toml", COMAU + 2 * ('[[obstacles]]\nname = "ball"\nkind = "sphere"\n'
              'center = [3, 0, 0]\nradius = 0.1\n')), listed=False),
    Case("obstacle frames = []", SIM,
         ["scenario.toml: [[obstacles]] 'ball' frames: expected at least one frame name, got []; "
          "leave frames out for the tool frame ('tool')"],
         text("scenario.toml", COMAU + '[[obstacles]]\nname = "ball"\nkind = "sphere"\n'
              'center = [3, 0, 0]\nradius = 0.1\nframes = []\n'), listed=False),
    Case("obstacle frame fixed to the base", SIM,
         ["scenario.toml: [[obstacles]] 'ball' frames: frame 'base_link' of robot "
          "'comau_smart_six' is fixed to the base: no joint moves it, so its distance to the "
          "obstacle never changes; expected frames on the arm"],
         text("scenario.toml", COMAU + '[[obstacles]]\nname = "ball"\nkind = "sphere"\n'
              'center = [3, 0, 0]\nradius = 0.1\nframes = ["base_link"]\n'), listed=False),
    Case("obstacle radii not one per frame", SIM,
         ["scenario.toml: [[obstacles]] 'ball' radii: expected 2 radii >= 0 (m), one per frame, "
          "got 1 number"],
         text("scenario.toml", COMAU + '[[obstacles]]\nname = "ball"\nkind = "sphere"\n'
              'center = [3, 0, 0]\nradius = 0.1\nframes = ["tool", "link_5"]\nradii = [0.1]\n'),
         listed=False),
    Case("start inside an obstacle's margin", SIM,
         ["scenario.toml: [[obstacles]] 'floor': the arm starts 0.925 m inside obstacle 'floor'"],
         text("scenario.toml", COMAU + '[[obstacles]]\nname = "floor"\nkind = "plane"\n'
              'point = [0, 0, 2]\nnormal = [0, 0, 1]\n'), listed=False),
    # a gain's error names what made it fail: here the file's, not --controller (issue 29)
    Case("posture gain too fast, another controller", [*SIM, "--controller", "k"],
         ["scenario.toml: [posture] gain: 2500 1/s cannot be followed at the step 0.001 s"],
         text("scenario.toml", '[robot]\nname = "panda"\n[time]\nhorizon = 0.2\n'
              "[posture]\ngain = 2500.0\n"), listed=False),
    Case("--step that the plant step no longer divides", [*SIM, "--step", "0.00015"],
         ["--step: the plant step 0.0001 s does not divide the control step 0.00015 s"],
         text("scenario.toml", '[robot]\nname = "ur5"\n[time]\nhorizon = 0.03\n'
              '[trajectory]\nat = "start"\n[plant]\nkind = "dynamic"\n'), listed=False),
    Case("a swept value twice", ["sweep", "--over", "weights.r=0.1,0.01,0.1", "-o", "r.csv"],
         ["weights.r: 0.1 is given twice; expected each value once"], listed=False),
    # the live loop's options (dqlqr run)
    Case("run on an unknown arm", ["run", *SHORT, "--arm", "robot"],
         ["--arm: expected one of mujoco, ros2, sim, got 'robot'"], listed=False),
    Case("run at a rate of 0", ["run", *SHORT, "--rate", "0"],
         ["--rate: expected cycles per second > 0, got 0.0"], listed=False),
    Case("run longer than the horizon", ["run", *SHORT, "--duration", "5"],
         ["--duration: 5 s is longer than the scenario's horizon 0.2 s (the controller answers "
          "only inside it); use --duration <= the horizon or a longer [time] horizon"],
         listed=False),
    Case("run --out of another suffix", ["run", *SHORT, "--out", "t.csv"],
         ["--out t.csv: expected a file name ending in .npz, got .csv"], listed=False),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_in_process(tmp_path: Path, case: Case) -> None:
    check_bad_input(tmp_path, case, "runner")


SCRIPT_CASES = [c for c in CASES if c.listed]


@pytest.mark.parametrize("case", SCRIPT_CASES, ids=[c.id for c in SCRIPT_CASES])
def test_bad_input_through_the_script(tmp_path: Path, case: Case) -> None:
    check_bad_input(tmp_path, case, "script")


def check_bad_input(folder: Path, case: Case, via: str) -> None:
    case.setup(folder)
    before = listing(folder)
    assert_refused(*RUN[via](case.args, folder), case.expect)
    assert listing(folder) == before


def assert_refused(code: int, out: str, err: str, expect: list[str]) -> None:
    """A refused input: exit 2, nothing on stdout, one line ``dqlqr: error: ...`` on stderr
    holding each of ``expect``."""
    assert code == 2, (code, out, err)
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("dqlqr: error: ")
    for want in expect:
        assert want in lines[0], lines[0]


def test_readme_catalogues_every_case(tmp_path: Path) -> None:
    """The error catalogue shows the real message of each case (regenerate: see below)."""
    missing = uncatalogued(CASES, tmp_path)
    assert not missing, f"{ERRORS.name} <!-- errors --> lacks these rows:\n" + "\n".join(missing)


def uncatalogued(
    cases: list[Case], tmp_path: Path, shown: Callable[[str, Path], str] = lambda m, _: m
) -> list[str]:
    """The rows of the error catalogue (``<!-- errors -->`` of :data:`ERRORS`) that ``cases``
    lack, as they would read: each case run in a folder of its own (``ABS`` in its arguments is
    that folder), its message as ``shown(message, folder)`` writes it."""
    block = ERRORS.read_text().split("<!-- errors -->")[1].split("<!-- /errors -->")[0]
    missing = []
    for i, case in enumerate(cases):
        folder = tmp_path / str(i)
        folder.mkdir()
        case.setup(folder)
        args = [a.replace("ABS", str(folder)) for a in case.args]
        _, _, err = run_runner(args, folder)
        message = shown(err.strip().removeprefix("dqlqr: error: "), folder)
        if markdown_cell(message) not in block:
            missing.append(
                f"| {case.id} | `dqlqr {' '.join(case.args)}` | {markdown_cell(message)} |"
            )
    return missing


def markdown_cell(message: str) -> str:
    return message.replace("|", "\\|")


# ------------------------------------------------------------------- acceptance points


def test_simulate_alone_runs_the_papers_lqr_case(tmp_path: Path) -> None:
    code, out, err = run_script(["simulate"], tmp_path)
    assert code == 0, err
    assert err == ""  # no progress bar: stderr is not a terminal
    assert out.splitlines()[0] == (
        "paper: comau_smart_six, lqr (r = 0.001, solver euler), 3000 steps of 0.001 s"
    )
    values = dict(re.findall(r"^\s+(\w+)\s+([-\d.]+)", out, flags=re.M))
    assert abs(float(values["error"]) - 0.450) < 0.01  # Table I: Err. 0.450
    assert abs(float(values["velocity"]) - 4.857) < 0.05  # Table I: Vel. 4.857
    assert listing(tmp_path) == []


def test_planned_schedule_gives_the_same_metrics(tmp_path: Path) -> None:
    code, out, _ = run_runner(["plan", "paper", "-o", "s.npz", "--json"], tmp_path)
    assert code == 0
    planned = json.loads(out)
    assert planned["steps"] == 3000 and planned["schedule"] == "s.npz"
    code, out, _ = run_runner(["simulate", "paper", "--schedule", "s.npz", "--json"], tmp_path)
    assert code == 0
    with_schedule = json.loads(out)
    code, out, _ = run_runner(["simulate", "paper", "--json"], tmp_path)
    direct = json.loads(out)
    assert with_schedule["schedule"] == "s.npz" and direct["schedule"] is None
    for key, value in direct["metrics"].items():
        assert abs(with_schedule["metrics"][key] - value) <= 1e-12 * max(1.0, abs(value)), key
    assert direct["controller"] == "lqr" and direct["gain"] == 0.001 and direct["steps"] == 3000
    assert direct["final_error"] == direct["metrics"]["final_error"]
    assert listing(tmp_path) == ["s.npz"]


def test_ur5_csv_reference_gives_the_analytic_error_and_ignores_row_signs(tmp_path: Path) -> None:
    motion = ur5_motion()
    write_csv(tmp_path / "ref.csv", samples(motion, UR5_HORIZON))
    write_csv(tmp_path / "flipped.csv", samples(motion, UR5_HORIZON, flip_seed=11))
    write_npz(tmp_path / "flipped.npz", samples(motion, UR5_HORIZON, flip_seed=12))
    results = {}
    for ref in ("ref.csv", "flipped.csv", "flipped.npz"):
        folder = tmp_path / ref.replace(".", "_")
        folder.mkdir()
        shutil.copy(tmp_path / ref, folder / ref)
        ur5_scenario(folder, ref)
        code, out, err = run_runner(["simulate", "ur5.toml", "--json"], folder)
        assert code == 0, err
        results[ref] = json.loads(out)["metrics"]
    analytic = dataclasses.replace(
        load_scenario(tmp_path / "ref_csv" / "ur5.toml"), trajectory=motion
    ).simulate()
    exact = analytic.meta["metrics"]["error"]
    assert abs(results["ref.csv"]["error"] - exact) <= 0.005 * exact
    assert results["flipped.csv"] == results["ref.csv"]  # bit-identical
    assert results["flipped.npz"] == results["ref.csv"]


def test_far_side_reference_is_turned_round_by_the_run(tmp_path: Path) -> None:
    # sign = "data" starts this reference on the far side of h(q0); the closed loop negates
    # it (issue 7), so the run is the one of sign = "start", with nothing to warn about
    write_csv(tmp_path / "ref.csv", samples(ur5_motion(), UR5_HORIZON))
    results = []
    for extra in ("", 'sign = "data"\n'):
        ur5_scenario(tmp_path, "ref.csv", extra)
        code, out, err = run_runner(
            ["simulate", "ur5.toml", "--horizon", "0.1", "--json"], tmp_path
        )
        assert code == 0 and err == ""
        results.append(json.loads(out)["metrics"])
    assert results[0] == results[1]


# ---------------------------------------------------------------------------- outputs


def test_outputs_are_written_and_readable(tmp_path: Path) -> None:
    args = ["simulate", *SHORT, "--controller", "kff", "--out", "t.npz", "--csv", "t.csv"]
    code, out, _ = run_runner([*args, "--plot", "f.png", "--json"], tmp_path)
    assert code == 0
    result = json.loads(out)
    assert result["controller"] == "kff" and result["gain"] == 10.0
    assert result["outputs"] == {"out": "t.npz", "csv": "t.csv", "plot": "f.png"}
    assert listing(tmp_path) == ["f.png", "t.csv", "t.npz"]
    trace = Trace.load(tmp_path / "t.npz")
    assert trace.t.size == 201 and trace.meta["metrics"] == result["metrics"]
    # both variations of the command, from the file's u (Table I's "Acc." and the du/dt integral)
    speed = np.linalg.norm(trace.u[:-1], axis=1)
    jumps = np.diff(np.vstack([np.zeros(8), trace.u[:-1]]), axis=0)
    want = {
        "speed_variation": trace.step * np.abs(np.diff(speed)).sum(),
        "command_variation": np.linalg.norm(jumps, axis=1).sum(),
    }
    for key, value in want.items():
        assert result["metrics"][key] == pytest.approx(value, rel=1e-12), key
    assert trace.meta["scenario"] == "paper"
    table = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, 0], trace.t)
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q_joint_1"] and header[-1] == "sigma_min"
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "t.npz").stat().st_mode & 0o777 == 0o666 & ~current_umask()


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_html_outputs(tmp_path: Path) -> None:
    code, _, err = run_runner(["simulate", "--horizon", "0.05", "--html", "p.html", "-q"], tmp_path)
    assert code == 0, err
    code, out, _ = run_runner(["simulate", "--horizon", "0.05", "--out", "t.npz"], tmp_path)
    assert code == 0
    code, out, err = run_runner(["view", "t.npz", "--html", "v.html"], tmp_path)
    assert code == 0, err
    assert out == "wrote v.html\n"
    for name in ("p.html", "v.html"):
        assert (tmp_path / name).read_text().lstrip().lower().startswith("<!doctype html")
    assert listing(tmp_path) == ["p.html", "t.npz", "v.html"]


FAILED_RUNS = [
    # refused before the loop: at 1 ms the joints cannot follow the gain of 3162 1/s that
    # r = 1e-10 plans (issue 7); a gain the scenario sets itself, as k, is bad input (issue 24)
    (["--r", "1e-10", "--solver", "lsoda"], "the closed loop would diverge: the joints follow "
     "each command for 0.001 s, and the feedback gain lambda_max(R^-1 P) at t = 0.097 s = 3162 "
     "1/s needs step * gain < 2, got 3.16; use a step below 0.000632 s or a smaller gain"),
]  # fmt: skip


@pytest.mark.parametrize("via", ["runner", "script"])
@pytest.mark.parametrize(("gain", "message"), FAILED_RUNS)
def test_failed_run_exits_1_and_writes_nothing(
    tmp_path: Path, via: str, gain: list[str], message: str
) -> None:
    args = ["simulate", *gain, "--horizon", "0.1", "--out", "t.npz"]
    code, out, err = RUN[via]([*args, "--csv", "t.csv", "--plot", "f.png"], tmp_path)
    assert code == 1
    assert out == ""
    assert err.splitlines() == [f"dqlqr: error: {message}"]
    assert listing(tmp_path) == []
    assert message in ERRORS.read_text().split("<!-- errors -->")[1]


def test_ctrl_c_exits_130_and_writes_nothing(tmp_path: Path) -> None:
    assert DQLQR is not None
    proc = subprocess.Popen(
        [DQLQR, "simulate", "--horizon", "60", "--out", "t.npz", "--csv", "t.csv"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert out == ""
    assert err.strip().endswith("dqlqr: interrupted")
    assert listing(tmp_path) == []


# ---------------------------------------------------------------- stdout, stderr, help


def test_json_is_one_object_and_progress_needs_a_terminal(tmp_path: Path) -> None:
    code, out, err = run_script(["simulate", *SHORT, "--json"], tmp_path)
    assert code == 0 and err == ""
    assert json.loads(out)["steps"] == 200  # exactly one JSON document, nothing else

    def on_terminal(args: list[str]) -> tuple[str, bytes]:
        assert DQLQR is not None
        master, slave = pty.openpty()
        proc = subprocess.Popen([DQLQR, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=slave)
        os.close(slave)
        seen = b""
        while True:
            ready, _, _ = select.select([master], [], [], 60)
            if not ready:
                break
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            seen += chunk
        os.close(master)
        stdout = proc.communicate(timeout=60)[0]
        assert proc.returncode == 0
        return stdout.decode(), seen

    out, seen = on_terminal(["simulate", *SHORT, "--json"])
    assert json.loads(out)["steps"] == 200
    assert b"simulate" in seen and b"100%" in seen and b"plan" in seen
    out, seen = on_terminal(["simulate", *SHORT, "--json", "--quiet"])
    assert json.loads(out)["steps"] == 200
    assert seen == b""


@pytest.mark.parametrize("command", ["robots", "reproduce", "plan", "simulate", "view"])
def test_every_command_has_help_with_an_example(command: str) -> None:
    result = CliRunner().invoke(app, [command, "--help"])
    assert result.exit_code == 0
    assert "Example" in result.stdout
    assert "dqlqr " + command in result.stdout.split("Example")[1]


def test_every_scenario_option_reaches_with_overrides() -> None:
    """The commands' scenario options are one table; each reaches ``Scenario.with_overrides``
    under its name, or as the ``[plant]`` key it names in ``plant_options``, and none is lost."""
    import inspect

    from dqlqr.scenario import Scenario
    from dqlqr.scenario.spec import SCHEMA
    from dqlqr_cli.loading import override_keywords
    from dqlqr_cli.options import SCENARIO_OPTIONS

    given = {name: i for i, name in enumerate(SCENARIO_OPTIONS)}
    keywords = override_keywords(given)
    plant = keywords.pop("plant_options")
    assert set(keywords) <= set(inspect.signature(Scenario.with_overrides).parameters)
    assert set(plant) <= set(SCHEMA["plant"]) - {"kind"}
    assert plant["step"] == given["plant_step"] and keywords["step"] == given["step"]
    assert sorted([*keywords.values(), *plant.values()]) == sorted(given.values())


#: Choice options typed in other cases than their choices' names (which are lower case).
ANY_CASE = [
    ["simulate", "--horizon", "0.02", "--controller", "KFF", "--json"],
    ["simulate", "--horizon", "0.02", "--solver", "RK4", "--json"],
    ["simulate", "--horizon", "0.02", "--robot", "ur5", "--plant", "Dynamic", "--inner", "PD"],
    ["plan", "--horizon", "0.02", "--solver", "LSODA", "-o", "s.npz", "--json"],
    ["reproduce", "--solver", "Euler", "--feedforward", "CURRENT", "--json"],
    ["run", "--horizon", "0.02", "--arm", "SIM", "--controller", "K", "--json"],
]
CHOICE_NAMES = {"kff", "k", "rk4", "lsoda", "euler", "dynamic", "pd", "current", "sim"}


@pytest.mark.parametrize("args", ANY_CASE, ids=[" ".join(a[:1] + a[-3:]) for a in ANY_CASE])
def test_choice_options_take_any_case(tmp_path: Path, args: list[str]) -> None:
    """``--solver RK4`` is ``--solver rk4`` in every command, as ``[controller] solver = "RK4"``
    is in a file: the same output (for ``run``, on the wall clock, the same controller and arm)."""
    named = [a.casefold() if a.casefold() in CHOICE_NAMES else a for a in args]
    assert named != args
    (tmp_path / "typed").mkdir()
    (tmp_path / "named").mkdir()
    code, out, err = run_runner(args, tmp_path / "typed")
    assert code == 0, err
    code, want, err = run_runner(named, tmp_path / "named")
    assert code == 0, err
    if args[0] == "run":
        got, expected = json.loads(out), json.loads(want)
        assert (got["arm"], got["controller"]) == (expected["arm"], expected["controller"])
    else:
        assert out == want


def test_simulate_help_lists_every_option() -> None:
    result = CliRunner().invoke(app, ["simulate", "--help"])
    options = re.findall(r"--[a-z]+", result.stdout)
    for opt in ("--schedule", "--controller", "--json", "--out", "--csv", "--plot", "--html",
                "--view", "--quiet", "--r", "--k", "--horizon", "--step", "--solver"):  # fmt: skip
        assert opt in options
    assert "\\[" not in result.stdout  # plain help (no rich markup): no escapes shown


def test_plan_text_output(tmp_path: Path) -> None:
    code, out, _ = run_runner(["plan", *SHORT, "-o", "s.npz", "--r", "0.05"], tmp_path)
    assert code == 0
    assert out == "planned paper: 200 steps of 0.001 s (solver euler, r = 0.05) -> s.npz\n"


def serve_until_ctrl_c(args: list[str], cwd: Path, url_on: str) -> tuple[int, str, str]:
    """Start a live view, wait for its URL, fetch the page, press Ctrl-C: (code, url line, rest).

    ``rest`` is what followed on the stream that did not carry the URL (stdout or stderr).
    """
    import urllib.request

    assert DQLQR is not None
    proc = subprocess.Popen(
        [DQLQR, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    stream = proc.stderr if url_on == "stderr" else proc.stdout
    assert stream is not None
    try:
        line = ""
        deadline = time.monotonic() + 90
        while "meshcat: http" not in line and time.monotonic() < deadline:
            line = stream.readline()
            if not line and proc.poll() is not None:
                break
        url = re.search(r"http://127\.0\.0\.1:\d+/static/", line)
        assert url is not None, line
        with urllib.request.urlopen(url.group(0), timeout=30) as page:
            assert page.status == 200
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    return proc.returncode, line, out if url_on == "stderr" else err


def test_view_serves_until_ctrl_c(tmp_path: Path) -> None:
    args = ["simulate", "--horizon", "0.05", "--json", "--out", "t.npz", "--view"]
    code, url, stdout = serve_until_ctrl_c(args, tmp_path, "stderr")
    assert code == 0
    assert url.startswith("meshcat: http://127.0.0.1:")  # on stderr: stdout carries the JSON
    assert json.loads(stdout)["outputs"] == {"out": "t.npz"}
    code, url, _ = serve_until_ctrl_c(["view", "t.npz"], tmp_path, "stdout")
    assert code == 0
    assert url.startswith("meshcat: http://127.0.0.1:")
    assert listing(tmp_path) == ["t.npz"]


def test_horizon_override_fits_a_reference_shorter_than_the_default_horizon(tmp_path: Path) -> None:
    """A 0.3 s CSV with no [time] table (default horizon 3 s) runs with --horizon 0.2; without
    the override it is refused naming [time] horizon, with a longer one naming --horizon."""
    reference(horizon=0.3)(tmp_path)
    (tmp_path / "scn.toml").write_text(
        '[robot]\nname = "comau_smart_six"\n[trajectory]\nkind = "csv"\npath = "ref.csv"\n'
    )
    code, out, err = run_runner(["simulate", "scn.toml", "--horizon", "0.2", "--json"], tmp_path)
    assert code == 0, err
    assert json.loads(out)["steps"] == 200
    code, _, err = run_runner(["simulate", "scn.toml"], tmp_path)
    assert code == 2 and "[time] horizon" in err and "covers [0, 0.3] s" in err
    code, _, err = run_runner(["simulate", "scn.toml", "--horizon", "0.5"], tmp_path)
    assert code == 2 and err.startswith("dqlqr: error: --horizon:"), err
