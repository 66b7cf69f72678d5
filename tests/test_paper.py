"""Section IV regenerated: Table I within the issue's tolerances, from the library and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dqlqr import paper


@pytest.fixture(scope="module")
def table(paper_traces):
    return {(r["controller"], r["gain"]): r for r in paper.rows(paper_traces)}


@pytest.mark.parametrize("case", paper.CASES, ids=lambda c: c.slug)
def test_error_and_velocity_match_table_i(table, case):
    row = table[(case.controller, case.gain)]
    published = paper.TABLE_I[(case.controller, case.gain)]
    assert row["error"] == pytest.approx(published["error"], rel=0.03)
    assert row["velocity"] == pytest.approx(published["velocity"], rel=0.015)
    assert row["relative_difference"]["error"] == pytest.approx(
        (row["error"] - published["error"]) / published["error"]
    )


def test_acceleration_keeps_the_papers_order(table):
    lqr = [table[("lqr", r)]["acceleration"] for r in paper.R_VALUES]
    assert lqr[0] < lqr[1] < lqr[2], "LQR acceleration must grow as r decreases"
    for kind in ("k", "kff"):
        assert table[(kind, paper.K_GAIN)]["acceleration"] >= 2 * lqr[2]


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
        out = []
        for axis in range(3):
            x, xd = trace.translation[sel, axis], trace.translation_d[sel, axis]
            misfit = [np.abs(x[s:] - xd[: len(xd) - s]).mean() for s in range(200)]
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
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "dqlqr_cli.app",
            "reproduce",
            "--json",
            "--quiet",
            "--plot",
            str(tmp_path),
            "--html",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    doc = json.loads(out.stdout)
    assert [r["controller"] for r in doc["rows"]] == ["lqr", "lqr", "lqr", "k", "kff"]
    for row in doc["rows"]:
        ours = table[(row["controller"], row["gain"])]
        assert row["error"] == pytest.approx(ours["error"], rel=1e-9)
        assert set(row["paper"]) == {"error", "velocity", "acceleration"}
    assert "scale" in doc["acceleration_note"]
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["fig1.png", "fig2.png"] + [f"{case.slug}.html" for case in paper.CASES])
    assert (tmp_path / "fig1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (tmp_path / "lqr_r0.001.html").read_text()
    assert "<html" in page.lower() and len(page) > 100_000


def test_cli_reproduce_into_a_missing_folder_exits_2_and_writes_nothing(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "dqlqr_cli.app",
            "reproduce",
            "--quiet",
            "--plot",
            str(tmp_path / "missing"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert "missing" in out.stderr and "does not exist" in out.stderr
    assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []
