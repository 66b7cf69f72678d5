"""``dqlqr sweep`` and :func:`dqlqr.sweep`: the grid, the rows against runs done one by one,
failed rows, determinism, the results file (Ctrl-C and resume through a real process), and
the frontier figure."""

from __future__ import annotations

import csv
import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dqlqr
from cli_runner import run_cli
from dqlqr.studies.axes import SweepError, parse_values, used_by
from dqlqr.studies.results import SweepTable, frontier_points
from dqlqr.studies.sweep import start_configurations

SHORT = '[robot]\nname = "comau_smart_six"\n[time]\nhorizon = 0.2\n'


def cli(args: list[str], cwd: Path) -> tuple[int, str, str]:
    if args[0] == "sweep" and "--workers" not in args:
        args = [*args, "--workers", "1"]  # in this process (tests/test_cluster.py: workers)
    return run_cli(args, cwd)


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture()
def short(tmp_path: Path) -> Path:
    (tmp_path / "short.toml").write_text(SHORT)
    return tmp_path


# ------------------------------------------------------------------------ the grid


def test_ranges_include_both_ends_and_lists_keep_toml_types() -> None:
    r = parse_values("weights.r", "log:1e-4:1:5")
    assert r == (1e-4, 1e-3, 1e-2, 1e-1, 1.0) or np.allclose(r, [1e-4, 1e-3, 1e-2, 1e-1, 1])
    assert r[0] == 1e-4 and r[-1] == 1.0
    assert parse_values("controller.k", "lin:1:40:40") == tuple(float(k) for k in range(1, 41))
    assert parse_values("controller.kind", "lqr, k,kff") == ("lqr", "k", "kff")
    assert parse_values("weights.r", "0.1,5") == (0.1, 5)
    assert parse_values("robot.q0", "[[0,0,0,0,0,0],[1,0,0,0,0,0]]")[1] == [1, 0, 0, 0, 0, 0]
    for bad in ("log:0:1:5", "lin:1:2", "lin:1:2:0", "log:1:x:3", "0.1,,0.2", ""):
        with pytest.raises(SweepError, match=r"^weights\.r: expected"):
            parse_values("weights.r", bad)


def test_keys_a_controller_does_not_use_do_not_multiply_its_runs() -> None:
    assert not used_by("weights.r", "k") and not used_by("controller.solver", "kff")
    assert not used_by("controller.k", "lqr") and used_by("time.step", "k")
    table = dqlqr.sweep(
        "paper",
        over={
            "weights.r": [0.1, 0.01],
            "controller.kind": ["lqr", "k", "kff"],
            "controller.k": [5.0, 10.0, 20.0],
            "time.horizon": [0.05],
        },
    )
    kinds = list(table["controller.kind"])
    assert kinds.count("lqr") == 2 and kinds.count("k") == 3 and kinds.count("kff") == 3
    lqr = table["controller.kind"] == "lqr"
    assert np.all(np.isnan(table["controller.k"][lqr]))
    assert np.all(np.isnan(table["weights.r"][~lqr]))
    assert list(table["run"]) == list(range(8)) and table.ok.all()


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ("weights.rr=0.1", "weights.rr: unknown scenario key; .* did you mean weights.r?"),
        ("weights.r=log:1:0:3", "weights.r: expected log:start:stop:count"),
        ("weights.r=abc", r"weights.r = abc: .*\[weights\] r: expected"),
        ("controller.kind=lqr,pid", r"controller.kind = pid: .*\[controller\] kind: expected one"),
        ("time.step=0.0007", r"time.step = 0.0007: .*\[time\] step"),
        ("weights.r", "expected KEY=VALUES"),
    ],
)
def test_bad_axes_exit_2_naming_the_key_before_any_run(
    short: Path, over: str, message: str
) -> None:
    code, out, err = cli(["sweep", "short.toml", "--over", over, "-o", "r.csv"], short)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("dqlqr: error: ")
    assert re.search(message, err), err
    assert sorted(p.name for p in short.iterdir()) == ["short.toml"]


# ----------------------------------------------------------- rows against simulate


def simulate_json(args: list[str], cwd: Path) -> dict:
    """The numbers ``dqlqr simulate --json`` reports: its ``metrics`` and its ``cost``."""
    code, out, err = cli(["simulate", *args, "--json", "-q"], cwd)
    assert code == 0, err
    result = json.loads(out)
    counts = {f"limits.{k}": v for k, v in result["limits"].items() if type(v) in (int, float)}
    return {**result["metrics"], "cost": result["cost"], **counts}


def test_rows_equal_the_runs_done_one_by_one_with_simulate(short: Path) -> None:
    code, out, err = cli(
        [
            "sweep",
            "short.toml",
            "--over",
            "weights.r=0.1,0.003",
            "--over",
            "controller.kind=lqr,k,kff",
            "--over",
            "controller.k=4,12",
            "--starts",
            "1",
            "--spread",
            "0.3",
            "--seed",
            "7",
            "--batch-size",
            "3",
            "-o",
            "r.csv",
            "--json",
        ],
        short,
    )
    assert code == 0, err
    summary = json.loads(out)
    assert {k: summary[k] for k in ("runs", "ok", "failed")} == {"runs": 12, "ok": 12, "failed": 0}
    assert set(summary) == {"runs", "ok", "failed", "seconds", "outputs", "receding", "frontier"}
    assert summary["receding"] is None  # the LQR of the whole horizon
    rows = read_rows(short / "r.csv")
    names = list(rows[0])
    metrics = list(simulate_json(["short.toml"], short))
    assert {"error", "velocity", "cost"} <= set(metrics)
    assert names == ["run", "weights.r", "controller.kind", "controller.k", "start"] + metrics + [
        "status"
    ]
    starts = {}
    for row in rows:
        if row["start"] == "1":  # the random start: the same one at every grid point
            starts.setdefault("q", row)
    for row in (rows[0], rows[3], rows[5], rows[10], rows[11]):
        args = ["--controller", row["controller.kind"]]
        args += ["--r", row["weights.r"]] if row["weights.r"] else ["--k", row["controller.k"]]
        scenario = "short.toml"
        if row["start"] == "1":
            q = start_configurations(dqlqr.load_scenario(short / "short.toml"), 1, 0.3, 7)[1]
            (short / "start.toml").write_text(
                SHORT.replace("\n[time]", f"\nq0 = {q.tolist()}\n[time]")
            )
            scenario = "start.toml"
        alone = simulate_json([scenario, *args], short)
        assert row["status"] == "ok"
        for name in metrics:
            # peak_command_rate is a jump ||u_k - u_(k-1)|| divided by the step (0.001 s here):
            # compared as the jump, the same 1e-12 as the others (as a rate, the batch's
            # rounding of the jump shows 1000 times larger)
            scale = 0.001 if name == "peak_command_rate" else 1.0
            diff = abs(float(row[name]) - alone[name]) * scale
            assert diff <= 1e-12, (row["run"], name)


def test_starts_lie_within_the_spread_inside_the_joint_limits(comau) -> None:
    scn = dqlqr.load_scenario("paper")
    q = start_configurations(scn, 200, 2.0, 3)
    assert np.array_equal(q[0], scn.q0)
    assert np.all(np.abs(q[1:] - scn.q0) <= 2.0)
    assert np.all(q >= comau.lower_limits) and np.all(q <= comau.upper_limits)
    assert np.ptp(q[1:], axis=0).min() > 1.0  # spread out, not stuck at q0
    again = start_configurations(scn, 200, 2.0, 3)
    assert np.array_equal(q, again)


def test_a_run_that_diverges_mid_sweep_is_a_row_and_the_sweep_goes_on(short: Path) -> None:
    over = "disturbance.linear=[[0,0,0],[1e305,0,0],[0,0,0.01]]"
    code, out, err = cli(
        ["sweep", "short.toml", "--over", "controller.kind=k", "--over", over, "-o", "r.csv"]
        + ["--json"],
        short,
    )
    assert code == 0, err
    summary = json.loads(out)
    assert (summary["ok"], summary["failed"]) == (2, 1)
    rows = read_rows(short / "r.csv")
    assert [r["status"] for r in rows][::2] == ["ok", "ok"]
    assert "diverged at t = " in rows[1]["status"] and rows[1]["error"] == ""
    (short / "drift.toml").write_text(SHORT + "[disturbance]\nlinear = [0, 0, 0.01]\n")
    alone = simulate_json(["drift.toml", "--controller", "k"], short)
    assert abs(float(rows[2]["error"]) - alone["error"]) <= 1e-12


def test_the_file_is_the_same_bit_for_bit_whatever_the_batch_size(short: Path) -> None:
    over = ["--over", "weights.r=0.1,0.01,0.001", "--over", "controller.kind=lqr,kff"]
    for n, size in (("a", "1"), ("b", "4"), ("c", "4")):
        code, _, err = cli(
            ["sweep", "short.toml", *over, "-o", f"{n}.csv", "--batch-size", size], short
        )
        assert code == 0, err
    assert (short / "a.csv").read_bytes() == (short / "b.csv").read_bytes()
    assert (short / "b.csv").read_bytes() == (short / "c.csv").read_bytes()
    a = read_rows(short / "a.csv")
    assert {"error", "velocity", "final_error"} <= set(a[0])
    # resuming a finished file with another batch size runs nothing and leaves it as it is
    before = (short / "b.csv").read_bytes()
    code, _, err = cli(["sweep", "short.toml", *over, "-o", "b.csv", "--batch-size", "2"], short)
    assert code == 0, err
    assert (short / "b.csv").read_bytes() == before


# ----------------------------------------------------------------- the results file


def test_a_file_of_another_sweep_is_refused_and_left_alone(short: Path) -> None:
    args = ["sweep", "short.toml", "--over", "weights.r=0.1,0.01", "-o", "r.csv"]
    assert cli(args, short)[0] == 0
    before = (short / "r.csv").read_bytes()
    assert cli(args, short)[0] == 0  # the same sweep: complete already, the same file
    assert (short / "r.csv").read_bytes() == before
    code, _, err = cli([*args[:3], "weights.r=0.1,0.02", *args[4:]], short)
    assert code == 2 and "r.csv: exists, a results file of a different sweep" in err
    assert (short / "r.csv").read_bytes() == before
    (short / "mine.csv").write_text("my,own\n1,2\n")
    code, _, err = cli([*args[:5], "mine.csv"], short)
    assert code == 2 and "without mine.csv.sweep.json" in err
    assert (short / "mine.csv").read_text() == "my,own\n1,2\n"
    code, _, err = cli([*args[:3], "weights.r=0.1,0.02", *args[4:], "--overwrite"], short)
    assert code == 0 and read_rows(short / "r.csv")[1]["weights.r"] == "0.02"


def test_ctrl_c_leaves_completed_batches_and_the_same_command_finishes_the_file(
    short: Path,
) -> None:
    # 160 runs in batches of one: long enough (a few seconds) for Ctrl-C to land mid-sweep
    args = ["sweep", "short.toml", "--over", "weights.r=log:1e-3:1e-1:40"]
    args += ["--over", "controller.kind=lqr,k", "--starts", "1", "--batch-size", "1", "-q"]
    args += ["--workers", "1"]
    assert cli([*args, "-o", "whole.csv"], short)[0] == 0
    whole = (short / "whole.csv").read_bytes()
    cmd = [sys.executable, "-m", "dqlqr_cli.app", *args, "-o", "r.csv"]
    proc = subprocess.Popen(cmd, cwd=short, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        path = short / "r.csv"
        if path.exists() and len(path.read_text().splitlines()) >= 4:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    partial = read_rows(short / "r.csv")
    assert 3 <= len(partial) < 160, len(partial)
    assert [r["run"] for r in partial] == [str(i) for i in range(len(partial))]
    assert whole.startswith((short / "r.csv").read_bytes())
    assert not [p for p in short.iterdir() if p.name.endswith(".tmp")]
    done = subprocess.run(cmd, cwd=short, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (short / "r.csv").read_bytes() == whole


# ------------------------------------------------------------------ API and figure


def test_api_table_is_columns_by_name_and_a_dataframe(short: Path) -> None:
    table = dqlqr.sweep(
        short / "short.toml",
        over={"weights.r": "log:1e-3:1e-1:3", "controller.kind": ["lqr", "kff"]},
        starts=2,
        spread=0.05,
    )
    assert table.n_runs == 12 and table["error"].dtype == np.float64
    assert table.swept == ("weights.r", "controller.kind")
    points = frontier_points(table)
    assert sorted(len(p.runs) for p in points) == [3] * 4
    for p in points:  # the median and the 10-90 % band over a point's three starts
        err = table["error"][p.runs]
        assert p.error == np.median(err) and p.error_band == tuple(np.percentile(err, [10, 90]))
    from dqlqr.viz.frontier import plot_frontier

    fig = plot_frontier(table, short / "f.svg")
    assert (short / "f.svg").read_text().lstrip().startswith("<?xml")
    assert len(fig.axes[0].patches) == 1  # the LQR band (K+FF has one point: error bars)
    assert "3 starts" in fig.axes[0].get_title()
    assert isinstance(table, dict) and all(v.shape == (12,) for v in table.values())


def test_the_table_is_a_dataframe_when_pandas_is_there() -> None:
    pandas = pytest.importorskip("pandas")
    table = dqlqr.sweep("paper", over={"time.horizon": [0.05], "weights.r": [0.1, 0.01]})
    frame = pandas.DataFrame(table)
    assert list(frame.columns) == list(table) and len(frame) == 2
    assert frame["error"].tolist() == table["error"].tolist()


def test_frontier_marks_exactly_the_non_dominated_points(tmp_path: Path) -> None:
    table = dqlqr.sweep(
        "paper",
        over={
            "time.horizon": [0.1],
            "weights.r": [1.0, 0.1, 0.01, 0.001],
            "controller.kind": ["lqr", "k", "kff"],
            "controller.k": [1.0, 5.0, 20.0],
        },
    )
    points = frontier_points(table)
    assert len(points) == 10
    for p in points:  # brute force: nobody at least as good on both, better on one
        beaten = any(
            q.error <= p.error
            and q.velocity <= p.velocity
            and (q.error, q.velocity) != (p.error, p.velocity)
            for q in points
        )
        assert p.nondominated == (not beaten)
    assert [f["error"] for f in table.frontier()] == sorted(
        (f["error"] for f in table.frontier()), reverse=True
    )
    from dqlqr.viz.frontier import plot_frontier

    # runs of another horizon than the paper's: Table I is drawn only when asked for
    fig = plot_frontier(table, tmp_path / "f.png")
    assert not any("(paper)" in t.get_text() for t in fig.axes[0].texts)
    fig = plot_frontier(table, tmp_path / "f.png", paper_points=True)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert "LQR r=0.1 (paper)" in labels and "K+FF k=10 (paper)" in labels
    assert any(t.startswith("r=") for t in labels) and any(t.startswith("k=") for t in labels)
    assert math.isclose(fig.axes[0].collections[0].get_offsets()[0][0], points[0].velocity)


def test_frontier_names_the_window_of_a_receding_horizon_lqr(tmp_path: Path) -> None:
    """A receding-horizon LQR ([controller] window, replan) is not the LQR of the whole
    horizon: its curve's legend names the window and the replanning period, or the swept key's
    values where they are swept; the LQR of the whole horizon's names neither."""
    from dqlqr.viz.frontier import plot_frontier

    def legend(scenario: str | Path, over: dict[str, list[float]]) -> list[str]:
        table = dqlqr.sweep(scenario, over=over)
        assert table.ok.all()
        texts = plot_frontier(table).axes[0].get_legend().get_texts()
        return [t.get_text() for t in texts if t.get_text() != "non-dominated"]

    path = tmp_path / "receding.toml"
    path.write_text(SHORT.replace("0.2", "0.05") + "[controller]\nwindow = 0.02\nreplan = 0.01\n")
    assert legend(path, {"weights.r": [0.1, 0.01]}) == [
        "LQR, window 0.02 s, replanned every 0.01 s"
    ]
    assert legend(path, {"controller.window": [0.02, 0.04]}) == [
        "LQR, replanned every 0.01 s (controller.window=0.02)",
        "LQR, replanned every 0.01 s (controller.window=0.04)",
    ]
    assert legend("paper", {"time.horizon": [0.05], "weights.r": [0.1, 0.01]}) == [
        "LQR (time.horizon=0.05)"
    ]


# ------------------------------------------- every key of the scenario file, swept (issue 24)

UR5_START = [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]
PANDA_START = [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8]
COMAU_URDF = Path(__file__).resolve().parents[1] / "urdf" / "comau_smart_six.urdf"
THETA0 = [0.0, 0.0, -1.5707963267948966, 0.0, 1.5707963267948966, 0.0]


def comau(**tables: dict) -> dict:
    return {"robot": {"name": "comau_smart_six"}, **tables}


def ur5(**tables: dict) -> dict:
    return {"robot": {"name": "ur5", "q0": UR5_START}, **tables}


def panda(**tables: dict) -> dict:
    return {"robot": {"name": "panda", "q0": PANDA_START}, **tables}


def comau_urdf(**robot: object) -> dict:
    return {"robot": {"urdf": str(COMAU_URDF), "frame": "tool", "q0": THETA0, **robot}}


DYNAMIC = {"kind": "dynamic", "noise": 0.001}
CSV = {"kind": "csv", "path": "ref.csv"}
#: Per key: the scenario's tables (besides [time] horizon = 0.02) and a value to sweep it to.
#: The value changes the run, but for the keys of SAME_RUN. A key not here (one added to the
#: reader since) is swept to the value its line in the reader's docstring shows. The COMAU
#: where it will do (it loads in milliseconds; the example-robot-data arms take a second).
KEY_CASES: dict[str, tuple[dict, object]] = {
    "robot.name": (ur5(), "ur3"),
    "robot.urdf": (comau_urdf(), str(COMAU_URDF)),
    "robot.frame": (comau(), "link_6"),
    "robot.package_dirs": (comau_urdf(), ["."]),
    "robot.locked_joints": (comau_urdf(locked_joints=["joint_1"], q0=THETA0[1:]), ["joint_6"]),
    "robot.q0": (comau(), [0.1, 0.0, -1.5, 0.0, 1.5, 0.0]),
    "time.horizon": (comau(), 0.03),
    "time.step": (comau(), 0.002),
    "trajectory.kind": (comau(trajectory=CSV), "csv"),
    "trajectory.path": (comau(trajectory=CSV), "ref2.csv"),
    "trajectory.sign": (comau(trajectory=CSV), "data"),
    "trajectory.center": (comau(), [1.0, 0.1, 1.5]),
    "trajectory.amplitude": (comau(), 0.05),
    "trajectory.orientation_offset": (comau(), [0.0, 1.0, 0.0, 0.0]),
    "trajectory.at": (comau(), "start"),
    "weights.s": (comau(), 0.5),
    "weights.q": (comau(), 3.0),
    "weights.r": (comau(), 0.02),
    "controller.kind": (comau(), "kff"),
    "controller.k": (comau(controller={"kind": "k"}), 3.0),
    "controller.solver": (comau(weights={"r": 1e-4}), "rk4"),
    "controller.feedforward": (comau(controller={"kind": "kff"}), "desired"),
    "controller.threshold": (comau(), 0.5),
    "controller.damping": (comau(controller={"threshold": 0.5}), 0.2),
    "disturbance.linear": (comau(), [0.05, 0.0, 0.0]),
    "disturbance.angular": (comau(), [0.0, 0.0, 0.3]),
    "disturbance.modelled": (comau(disturbance={"linear": [0.05, 0.0, 0.0]}), False),
    "limits.enforce": (comau(limits={"enforce": False, "velocity": [0.005] * 6}), True),
    "limits.velocity": (comau(limits={}), [0.005] * 6),
    "limits.velocity_scale": (comau(limits={"velocity": [0.01] * 6}), 0.3),
    "limits.position": (comau(limits={"position": False, "upper": [6, 6, 6, 0, 6, 6]}), True),
    "limits.lower": (comau(limits={}), [-6, -6, -6, -6, -6, 0.0]),
    "limits.upper": (comau(limits={}), [6, 6, 6, 0.0, 6, 6]),
    "posture.gain": (panda(posture={"q_home": [0.5, -0.5, 0, -2, 0, 1.6, 0]}), 5.0),
    "posture.q_home": (panda(posture={"gain": 5.0}), [0.5, -0.5, 0.0, -2.0, 0.0, 1.6, 0.0]),
    "plant.kind": (ur5(), "dynamic"),
    "plant.step": (ur5(plant=DYNAMIC), 0.0005),
    "plant.inner": (ur5(plant=DYNAMIC), "pd"),
    "plant.bandwidth": (ur5(plant=DYNAMIC), 20.0),
    "plant.torque_limits": (ur5(plant={**DYNAMIC, "torque_limits": False}), True),
    "plant.latency": (ur5(plant=DYNAMIC), 3),
    "plant.noise": (ur5(plant=DYNAMIC), 0.01),
    "plant.seed": (ur5(plant=DYNAMIC), 7),
}
#: Keys whose case above gives the same run as the scenario without it (still compared):
#: the same file named again, a package folder the URDF does not use, the default kind, a
#: sign the closed loop would choose anyway (it aligns the reference to each start), torque
#: limits the UR5 does not reach in 20 ms.
SAME_RUN = {
    "robot.urdf",
    "robot.package_dirs",
    "trajectory.kind",
    "trajectory.sign",
    "plant.torque_limits",
}


def documented_case(table: str, key: str) -> tuple[dict, object]:
    """``[table] key``'s example value in :mod:`dqlqr.scenario.toml`'s docstring, on the
    paper's scenario."""
    import tomllib

    from dqlqr.scenario import toml as reader

    tables: dict[str, dict] = {}
    current = None
    for line in (reader.__doc__ or "").splitlines():
        head = re.match(r"\s*\[\[?(\w+)\]\]?", line)
        if head:
            current = tables.setdefault(head.group(1), {})
            continue
        item = re.match(r"\s*(\w+) = (.+?)(\s+#.*)?$", line)
        if item and current is not None:
            try:
                current[item.group(1)] = tomllib.loads(f"v = {item.group(2)}")["v"]
            except tomllib.TOMLDecodeError:
                continue
    assert key in tables.get(table, {}), (
        f"[{table}] {key}: not in the reader's docstring with an example value; document it "
        "there (or give it a case in KEY_CASES)"
    )
    return comau(), tables[table][key]


def write_scenario(path: Path, tables: dict) -> Path:
    from test_fuzz import toml_table

    text = ""
    for name, table in tables.items():
        if isinstance(table, list):
            text += "".join(f"[[{name}]]\n" + toml_table(t) for t in table)
        else:
            text += f"[{name}]\n" + toml_table(table)
    path.write_text(text)
    return path


def single_run(path: Path) -> dict[str, float] | str:
    """The numbers ``dqlqr simulate`` reports for the scenario file, or its refusal."""
    from dqlqr.errors import InputError
    from dqlqr.scenario import load_scenario, reported_metrics

    try:
        scn = load_scenario(path)
    except InputError as exc:
        return str(exc)
    return reported_metrics(scn.simulate())


@pytest.fixture(scope="module")
def key_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dqlqr.trajectory import PaperTrajectory
    from reference_motion import samples, write_csv

    folder = tmp_path_factory.mktemp("keys")
    write_csv(folder / "ref.csv", samples(PaperTrajectory(), 0.05))  # type: ignore[arg-type]
    moved = PaperTrajectory(center=np.array([1.0, 0.1, 1.5]))
    write_csv(folder / "ref2.csv", samples(moved, 0.05, flip_seed=3))  # type: ignore[arg-type]
    return folder


def scenario_keys() -> list[str]:
    from dqlqr.scenario import SCHEMA

    return [f"{table}.{key}" for table, keys in SCHEMA.items() for key in keys]


@pytest.mark.parametrize("key", scenario_keys())
def test_a_sweeps_row_is_the_single_run_of_its_values_for_every_key(
    key_folder: Path, key: str
) -> None:
    """Every key of the reader (SCHEMA), swept, gives the row ``dqlqr simulate`` gives of the
    scenario file with that value (or the sweep refuses it, as an input error, before any
    run): no table or key is dropped."""
    from dqlqr.scenario.spec import ARRAY_TABLES

    table, _, name = key.partition(".")
    if table in ARRAY_TABLES:  # which entry's key to set, a sweep cannot say
        with pytest.raises(SweepError, match=rf"^{re.escape(key)}: .*array of tables"):
            dqlqr.sweep("paper", over={key: [1.0]})
        return
    known = key in KEY_CASES
    tables, value = KEY_CASES[key] if known else documented_case(table, name)
    tables = {**tables, "time": {"horizon": 0.02, **tables.get("time", {})}}
    base = write_scenario(key_folder / f"{key}.toml", tables)
    edited = json.loads(json.dumps(tables))
    if isinstance(edited.get(table), list):
        with pytest.raises(SweepError, match=rf"^{re.escape(key)}: .*array of tables"):
            dqlqr.sweep(base, over={key: [value]})
        return
    edited.setdefault(table, {})[name] = value
    alone = single_run(write_scenario(key_folder / f"{key}.alone.toml", edited))
    if isinstance(alone, str):
        assert not known, f"{key}: the case's scenario is refused: {alone}"
        with pytest.raises(SweepError, match=rf"^{re.escape(key)} = "):
            dqlqr.sweep(base, over={key: [value]})
        return
    row = dqlqr.sweep(base, over={key: [value]})
    assert list(row["status"]) == ["ok"]
    assert set(row.metric_names) == set(alone), key
    for metric, number in alone.items():
        assert row[metric][0] == pytest.approx(number, rel=1e-9, abs=1e-12), (key, metric)
    if known and key not in SAME_RUN:
        without = single_run(base)
        assert isinstance(without, dict)
        assert any(without.get(m) != pytest.approx(alone[m], rel=1e-6, abs=1e-12) for m in alone), (
            f"{key}: the case's value does not change the run; pick one that does"
        )


def _crowded_table() -> SweepTable:
    """A frontier as crowded as the paper's sweep of 120 runs: three families of 40 points
    whose gains bunch at one end (LQR's error against effort flattens as r falls), the paper's
    Table I points among them."""
    r = np.logspace(0, -4, 40)
    k = np.linspace(1.0, 40.0, 40)
    kinds = ["lqr"] * 40 + ["k"] * 40 + ["kff"] * 40
    velocity = np.concatenate([5.1 - 3.6 * r**0.25, 2.1 + 4.6 * (k / 40) ** 0.6, 5.4 + k / 30])
    error = np.concatenate([0.35 + 1.8 * r**0.3, 2.2 / (1 + k / 8), 1.7 / (1 + k / 1.6)])
    n = velocity.size
    columns = {
        "run": np.arange(n),
        "weights.r": np.concatenate([r, np.full(80, np.nan)]),
        "controller.kind": np.array(kinds, dtype=object),
        "controller.k": np.concatenate([np.full(40, np.nan), k, k]),
        "start": np.zeros(n, dtype=int),
        "error": error,
        "velocity": velocity,
        "status": np.array(["ok"] * n, dtype=object),
    }
    meta = {"scenario": "paper", "controller": "lqr", "r": 1e-3, "k": 10.0, "starts": 0}
    swept = ("weights.r", "controller.kind", "controller.k")
    return SweepTable(columns, swept, ("error", "velocity"), meta)


def test_frontier_labels_never_overlap(tmp_path: Path) -> None:
    """On a crowded frontier every label (the paper's five, the gains) stands inside the axes
    clear of every other label, of the legend and of every marker; the paper's all drawn,
    and some gains on each curve."""
    from dqlqr.viz.frontier import plot_frontier

    fig = plot_frontier(_crowded_table(), tmp_path / "f.png")
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts]
    texts = [text for text, _ in boxes]
    assert sum(text.endswith("(paper)") for text in texts) == 5
    assert {text[0] for text in texts if not text.endswith("(paper)")} == {"r", "k"}
    assert sum(text.startswith("k=") for text in texts) >= 6
    for i, (a, box) in enumerate(boxes):
        for b, other in boxes[:i]:
            assert not box.overlaps(other), (a, b)
        assert not box.overlaps(ax.get_legend().get_window_extent(renderer)), a
        frame = ax.get_window_extent(renderer)
        assert frame.contains(box.x0, box.y0) and frame.contains(box.x1, box.y1), a
        for collection in ax.collections:  # the rings and the stars
            for xy in ax.transData.transform(np.asarray(collection.get_offsets())):
                assert not box.contains(*xy), (a, xy)
