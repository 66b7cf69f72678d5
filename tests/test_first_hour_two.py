"""A new user's first hour, round two (issue 24): one test per class of trouble, each through
the installed ``dqlqr`` script in a subprocess, on arms and files other than the issue's."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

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
