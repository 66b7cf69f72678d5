"""Section IV regenerated: Table I within the issue's tolerances, from the library and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dqlqr import paper


def reproduce(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """``dqlqr reproduce ARGS`` as a child process of this interpreter (stdout and stderr)."""
    return subprocess.run(
        [sys.executable, "-m", "dqlqr_cli.app", "reproduce", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def table(paper_traces):
    return {(r["controller"], r["gain"]): r for r in paper.rows(paper_traces)}


@pytest.mark.parametrize("case", paper.CASES, ids=lambda c: c.slug)
def test_all_three_rows_match_table_i(table, paper_traces, case):
    """The 10 ms reading: Err., Vel. and Acc. (the speed variation) within 3% of Table I."""
    row = table[(case.controller, case.gain)]
    published = paper.TABLE_I[(case.controller, case.gain)]
    for key in ("error", "velocity", "acceleration"):
        assert row[key] == pytest.approx(published[key], rel=0.03), key
        assert row["relative_difference"][key] == pytest.approx(
            (row[key] - published[key]) / published[key]
        )
    metrics = paper_traces[case].meta["metrics"]
    assert row["acceleration"] == metrics["speed_variation"]
    assert row["command_variation"] == metrics["command_variation"]


def test_the_texts_remark_kff_against_lqr(table):
    """Section IV: K+FF's velocity and acceleration "respectively, 25% and 250% larger" than the
    LQR r = 0.001's; Table I's own numbers give 23% and 260%, ours 22% and 272%."""
    kff, lqr = table[("kff", paper.K_GAIN)], table[("lqr", 0.001)]
    assert kff["velocity"] / lqr["velocity"] - 1 == pytest.approx(0.22, abs=0.01)
    assert kff["acceleration"] / lqr["acceleration"] - 1 == pytest.approx(2.72, abs=0.02)


def test_1ms_reading_matches_err_and_vel_but_not_acc(paper_traces_1ms):
    """The first reading: Err. within 1.7%, Vel. within 0.3%, and Acc. about a tenth."""
    for row in paper.rows(paper_traces_1ms):
        diff = row["relative_difference"]
        assert abs(diff["error"]) < 0.018 and abs(diff["velocity"]) < 0.004, row["label"]
        assert diff["acceleration"] == pytest.approx(-0.9, abs=0.01), row["label"]


def test_what_pins_the_10ms_reading():
    """At 10 ms, the literal h* feed-forward puts K+FF's Err. 6.9% off, and the Euler Riccati
    solve puts the LQR's Acc. up to 4.2% off; lsoda gives rk4's rows to 1e-5 (3e-6 measured)."""
    kff = paper.CASES[-1]
    (literal,) = paper.rows(paper.run((kff,), feedforward="current"))
    assert literal["relative_difference"]["error"] == pytest.approx(0.069, abs=0.002)
    lqr = paper.CASES[:3]
    euler = paper.rows(paper.run(lqr, solver="euler"))
    worst = max(abs(r["relative_difference"]["acceleration"]) for r in euler)
    assert worst == pytest.approx(0.042, abs=0.002)
    rk4 = paper.rows(paper.run(lqr, solver="rk4"))
    lsoda = paper.rows(paper.run(lqr, solver="lsoda"))
    for a, b in zip(rk4, lsoda, strict=True):
        for key in ("error", "velocity", "acceleration", "final_error"):
            assert a[key] == pytest.approx(b[key], rel=1e-5), key


def test_error_effort_trade_off(table):
    """A smaller r buys a smaller error with a larger effort (Fig. 1's point)."""
    errors = [table[("lqr", r)]["error"] for r in paper.R_VALUES]
    efforts = [table[("lqr", r)]["velocity"] for r in paper.R_VALUES]
    assert errors == sorted(errors, reverse=True)
    assert efforts == sorted(efforts)


def test_lqr_has_no_phase_lag_after_the_ramp_unlike_k(paper_traces):
    """The lag is the time shift that best maps the tool path onto the reference's over
    [1.5, 2.8] s (per axis: argmin over s of mean |x(t + s) - x_d(t)|).

    The LQR (r = 0.001) follows with no lag (at most 5 ms on every axis); the K controller
    lags by about atan(pi / k) / pi = 97 ms (first-order response at the reference's pi rad/s).
    Bound on the LQR's error there: ||e|| < 0.012 (the r = 0.001 optimum trades this small
    error against effort).
    """
    by_slug = {c.slug: tr for c, tr in paper_traces.items()}

    def lags(trace):
        sel = (trace.t >= 1.5) & (trace.t <= 2.8)
        n_shifts = round(0.2 / trace.step)  # up to 200 ms, twice K's lag
        out = []
        for axis in range(3):
            x, xd = trace.translation[sel, axis], trace.translation_d[sel, axis]
            misfit = [np.abs(x[s:] - xd[: len(xd) - s]).mean() for s in range(n_shifts)]
            out.append(trace.step * int(np.argmin(misfit)))
        return np.array(out)

    lqr = by_slug["lqr_r0.001"]
    assert np.all(lags(lqr) <= 0.005)
    k_lags = lags(by_slug["k_k10"])
    assert np.all(np.abs(k_lags - np.arctan(np.pi / 10) / np.pi) < 0.015)
    late = (lqr.t >= 1.5) & (lqr.t <= 2.5)
    assert np.linalg.norm(lqr.e[late], axis=1).max() < 0.012


def test_format_table_shows_every_column(table):
    text = paper.format_table(list(table.values()))
    for label in ("LQR r=0.1", "LQR r=0.05", "LQR r=0.001", "K k=10", "K+FF k=10"):
        assert label in text
    assert "1.134" in text and "5.954" in text  # the paper's values


def test_cli_reproduce_json_plots_and_pages(table, tmp_path):
    """One `dqlqr reproduce --json --plot DIR --html DIR`: the rows, Fig. 1-2, a page per column."""
    out = reproduce("--json", "--quiet", "--plot", str(tmp_path), "--html", str(tmp_path))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert [r["controller"] for r in doc["rows"]] == ["lqr", "lqr", "lqr", "k", "kff"]
    for row in doc["rows"]:
        ours = table[(row["controller"], row["gain"])]
        assert set(row["paper"]) == {"error", "velocity", "acceleration"}
        for key in ("error", "velocity", "acceleration"):  # the acceptance: all within 3%
            assert row[key] == pytest.approx(ours[key], rel=1e-12)
            assert row[key] == pytest.approx(row["paper"][key], rel=0.03)
    assert (doc["step"], doc["feedforward"], doc["solver"]) == (0.01, "desired", "rk4")
    assert {k: v["metric"] for k, v in doc["row_metrics"].items()} == {
        "error": "error",
        "velocity": "velocity",
        "acceleration": "speed_variation",
    }
    assert "speed variation" in doc["acceleration_note"]
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["fig1.png", "fig2.png"] + [f"{case.slug}.html" for case in paper.CASES])
    assert (tmp_path / "fig1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (tmp_path / "lqr_r0.001.html").read_text()
    assert "<html" in page.lower() and len(page) > 100_000


def test_cli_reproduce_into_a_missing_folder_exits_2_and_writes_nothing(tmp_path):
    out = reproduce("--quiet", "--plot", str(tmp_path / "missing"), timeout=120)
    assert out.returncode == 2
    assert "missing" in out.stderr and "does not exist" in out.stderr
    assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_cli_reproduce_1ms_is_the_first_reading_exactly():
    """`dqlqr reproduce --step 0.001 --feedforward current`: the 1 ms golden rows to 1e-12."""
    golden = json.loads((Path(__file__).parent / "data" / "reproduce_golden.json").read_text())
    out = reproduce("--json", "--quiet", "--step", "0.001", "--feedforward", "current")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert (doc["step"], doc["feedforward"], doc["solver"]) == (0.001, "current", "euler")
    for row, want in zip(doc["rows"], golden["rows"], strict=True):
        for key in ("error", "velocity", "command_variation", "final_error", "peak_joint_speed"):
            assert row[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key


def test_cli_reproduce_bad_feedforward_exits_2():
    out = reproduce("--quiet", "--feedforward", "h", timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip() == (
        "dqlqr: error: --feedforward: expected 'current' (the paper's) or 'desired', got 'h'"
    )


def test_readme_table_is_the_commands_output():
    """The README's Table I block is `dqlqr reproduce`'s output today, not typed."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "readme_reproduce_table.py"
    out = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_table_i_rests_on_a_second_implementation_dq_robotics(table, comau):
    """The 10 ms rows from DQ Robotics' kinematics and closed loops, the rows computed from its
    ``e`` and ``u`` by Table I's formulas (tests/dqrobotics_peer.py): every row equals ours to
    rounding, and the paper's within 3%, so Table I does not rest on a golden recorded from
    this code alone."""
    from dqrobotics_peer import KEYS, check_peer_model, comau_dqrobotics, peer_rows

    check_peer_model(comau_dqrobotics(), comau)
    peer = peer_rows(comau)
    assert len(peer) == len(table) == 5
    for row in peer:
        ours = next(r for r in table.values() if r["label"] == row["label"])
        for key in KEYS:
            assert row[key] == pytest.approx(ours[key], rel=1e-12), (row["label"], key)
            assert abs(row["relative_difference"][key]) < 0.03, (row["label"], key)
