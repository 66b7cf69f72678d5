"""Robustness through scenario files and the command line (issue 7).

Damping and limits are reachable from a scenario file and ``dqlqr simulate``; the JSON says
how often a limit engaged; a long horizon runs in memory that grows linearly with the steps.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dqlqr.control import Pseudoinverse
from dqlqr.scenario import load_scenario
from dqlqr_cli.app import app

COMAU = '[robot]\nname = "comau_smart_six"\n'
DQLQR = shutil.which("dqlqr")


def run(args: list[str]) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, args)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


def scenario(tmp_path: Path, text: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return str(path)


def test_threshold_and_damping_reach_the_controller(tmp_path: Path) -> None:
    path = scenario(tmp_path, COMAU + '[controller]\nkind = "k"\nthreshold = 0.5\ndamping = 0.2\n')
    scn = load_scenario(path)
    assert scn.controller().pinv == Pseudoinverse(threshold=0.5, damping=0.2)
    assert scn.describe()["threshold"] == 0.5 and scn.describe()["damping"] == 0.2
    # the paper's run has s_min >= 0.058: damping switched on below 0.5 changes it
    results = {}
    for name, text in (("default", COMAU), ("damped", Path(path).read_text())):
        p = scenario(tmp_path, text.replace('kind = "k"\n', ""))
        code, out, err = run(["simulate", p, "--controller", "k", "--horizon", "0.5", "--json"])
        assert code == 0, err
        results[name] = json.loads(out)["metrics"]
    assert results["damped"]["error"] > 1.01 * results["default"]["error"]
    code, out, _ = run(["simulate", "--controller", "k", "--horizon", "0.5", "--json"])
    assert json.loads(out)["metrics"] == results["default"]  # the defaults are the paper's


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[controller]\nthreshold = -1\n", "[controller] threshold: expected a number >= 0"),
        ("[controller]\ndamping = nan\n", "[controller] damping: expected a number >= 0"),
        ("[limits]\nvelocity = [1.0, 2.0]\n", "[limits] velocity: expected true, false or 6"),
        ("[limits]\nvelocity = [1, 1, 1, 1, 1, 0]\n", "[limits] velocity: expected numbers > 0"),
        ("[limits]\nvelocity_scale = 0\n", "[limits] velocity_scale: expected a number > 0"),
        ("[limits]\nposition = 1\n", "[limits] position: expected true or false, got 1"),
        ("[limits]\nenforce = \"yes\"\n", '[limits] enforce: expected true or false, got "yes"'),
        ("[limits]\nupper = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
         "[robot] q0: joint 'joint_5' = 1.5708 is outside its position limits [-6.28319, 0]"),
        ("[limits]\nlower = [1.0]\n", "[limits] lower: expected 6 joint values, got 1 number"),
        ("[limits]\nspeed = 1\n", "[limits] speed: unknown key, expected one of enforce"),
        ("[posture]\ngain = -1\n", "[posture] gain: expected a number >= 0 (1/s), got -1"),
        ("[posture]\nq_home = [0.0]\n", "[posture] q_home: expected 6 joint values, got 1"),
        # found by the fuzzing: 1e10 steps ran out of memory with a traceback
        ("[time]\nhorizon = 0.01\nstep = 1e-12\n",
         "[time] step: 1e-12 s makes 1e+10 steps of the horizon 0.01 s, more than the 10,000,000"),
        # found by the fuzzing: a key with a line break, still one line (escaped)
        ('[limits]\n"a\\r\\nb" = 1\n', "[limits] a\\r\\nb: unknown key, expected one of"),
    ],
)  # fmt: skip
def test_bad_limit_and_damping_keys_exit_2_naming_the_key(
    tmp_path: Path, text: str, message: str
) -> None:
    code, out, err = run(["simulate", scenario(tmp_path, COMAU + text), "--json"])
    assert code == 2 and out == ""
    assert err.startswith("dqlqr: error: ") and len(err.splitlines()) == 1
    assert message in err, err


def test_the_json_reports_how_often_each_limit_engaged(tmp_path: Path) -> None:
    code, out, err = run(["simulate", "--controller", "k", "--json"])
    assert code == 0, err
    free = json.loads(out)["limits"]
    assert free == {
        "enforced": False,
        "velocity_limited_steps": 0,
        "position_limited_steps": 0,
        "acceleration_limited_steps": 0,
        "obstacle_limited_steps": 0,
        "steps_over_urdf_velocity_limits": 152,
    }
    assert json.loads(out)["constraints"] is None
    code, out, err = run(["simulate", "--controller", "k", "--limits", "--json"])
    assert code == 0, err
    result = json.loads(out)
    limited = result["limits"]
    assert limited["enforced"] is True and limited["source"] == "urdf"
    assert limited["method"] == "qp"  # the default once enforced (issue 21)
    # the QP keeps each joint at its own limit where the task needs it (the scaling slowed
    # all joints together): velocity rows active on more steps, the fastest joint at its limit
    assert limited["velocity_limited_steps"] == 226 and limited["position_limited_steps"] == 0
    assert limited["steps_over_urdf_velocity_limits"] == 0
    assert result["metrics"]["peak_joint_speed"] == pytest.approx(9.599310885969)
    assert result["constraints"]["active_steps"] == 226
    # a [limits] table does the same; --no-limits turns it off again
    path = scenario(tmp_path, COMAU + '[controller]\nkind = "k"\n[limits]\n')
    code, out, _ = run(["simulate", path, "--json"])
    assert json.loads(out)["limits"]["velocity_limited_steps"] == 226
    code, out, _ = run(["simulate", path, "--no-limits", "--json"])
    assert json.loads(out)["limits"] == free
    code, out, _ = run(["simulate", "--controller", "k", "--limits"])
    assert "joint limits (qp): a velocity row active on 226 of 3000 steps" in out
    # method = "scale": the earlier scaling, as it was
    path = scenario(tmp_path, COMAU + '[controller]\nkind = "k"\n[limits]\nmethod = "scale"\n')
    code, out, _ = run(["simulate", path, "--json"])
    scaled = json.loads(out)
    assert scaled["limits"]["velocity_limited_steps"] == 203
    assert scaled["metrics"]["peak_joint_speed"] == pytest.approx(7.853981633974)
    code, out, _ = run(["simulate", path])
    assert "joint limits: velocity scaled on 203 of 3000 steps" in out


def test_scenario_limits_and_posture_reach_the_run(tmp_path: Path) -> None:
    text = (
        COMAU
        + "[time]\nhorizon = 1.0\n"
        + '[controller]\nkind = "kff"\n'
        + "[limits]\nvelocity_scale = 0.5\nupper = [6.3, 0.3, 6.3, 6.3, 6.3, 6.3]\n"
        + "[posture]\ngain = 2.0\n"
    )
    scn = load_scenario(scenario(tmp_path, text))
    trace = scn.simulate()
    assert np.all(trace.q[:, 1] <= 0.3) and trace.q[:, 1].max() == 0.3
    vmax = 0.5 * scn.robot.velocity_limits
    assert np.all(np.abs(trace.qdot) <= vmax * (1 + 1e-12))
    report = trace.meta["limits"]
    assert report["velocity_limited_steps"] > 0 and report["position_limited_steps"] > 0
    assert trace.meta["posture"]["gain"] == 2.0
    assert trace.meta["posture"]["q_home"] == list(scn.robot.home)
    text_off = text.replace("[limits]\n", "[limits]\nenforce = false\n")
    assert load_scenario(scenario(tmp_path, text_off)).limits is None


# ----------------------------------------------------------------------- long horizons


def peak_rss_mb(args: list[str], cwd: Path) -> float:
    """The peak resident memory in MB of one ``dqlqr`` run in a subprocess."""
    assert DQLQR is not None
    proc = subprocess.Popen(
        [DQLQR, *args], cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    _, status, usage = os.wait4(proc.pid, 0)
    assert status == 0, proc.stderr.read() if proc.stderr else status
    return usage.ru_maxrss / 1024.0


def test_memory_grows_linearly_and_ten_minutes_at_1_khz_fit(tmp_path: Path) -> None:
    """Peak memory at two horizons: a per-step cost that puts 10 min at 1 kHz under 1.5 GB.

    (``DQLQR_LONG=1`` runs the 10 minutes themselves, about 40 s.) The trace has to hold
    every step; the rest (plan, schedule) must not grow faster.
    """
    args = ["simulate", "--quiet", "--json", "--out", "t.npz", "--horizon"]
    short = peak_rss_mb([*args, "5"], tmp_path)
    long_ = peak_rss_mb([*args, "65"], tmp_path)
    per_step_kb = (long_ - short) * 1024.0 / 60_000
    ten_minutes_mb = short + per_step_kb * 600_000 / 1024.0
    assert per_step_kb < 2.0, (short, long_)
    assert ten_minutes_mb < 1536.0
    if os.environ.get("DQLQR_LONG") == "1":
        peak = peak_rss_mb([*args, "600"], tmp_path)
        assert peak < 1536.0
        assert peak < 1.2 * ten_minutes_mb + 50  # the line drawn above holds
    assert (tmp_path / "t.npz").is_file()
