"""Fuzzing the command line with scenario files and CSV references (issue 7).

For any input, ``dqlqr simulate`` either succeeds, writing output files without a NaN, or
exits 2 (bad input) or 1 (a run that failed, e.g. a gain so large the commands overflow) with
one ``dqlqr: error:`` line; never a traceback, never a partial file. Inputs are near-valid
most of the time, so that the fuzzing gets past the parser into planning and simulating; the
horizons are tiny, so that an example costs milliseconds.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from dqlqr.loop import Trace
from dqlqr_cli.app import app

EXAMPLES = int(os.environ.get("DQLQR_FUZZ_EXAMPLES", "60"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=os.environ.get("DQLQR_FUZZ_RANDOM") != "1",
)

NAN, INF = float("nan"), float("inf")
ODD_NUMBERS = [0, 0.0, -0.0, -1, 1e-300, 1e-12, 1e300, NAN, INF, -INF, 2**63, True]
ODD_VALUES = [*ODD_NUMBERS, "", "x", "lqr", [], [1.0], [[0.0, 1.0]], {"a": 1}]


def anything() -> st.SearchStrategy[Any]:
    """Any TOML value, biased to the numbers and shapes that break parsers."""
    scalars = st.one_of(
        st.sampled_from(ODD_VALUES),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(2**70), 2**70),
        st.text(max_size=8),
        st.booleans(),
    )
    return st.recursive(scalars, lambda inner: st.lists(inner, max_size=9), max_leaves=20)


def pick(*good: Any) -> st.SearchStrategy[Any]:
    """One of the values given (mostly valid ones)."""
    return st.sampled_from(list(good))


def vec(n: int, lo: float = -1.0, hi: float = 1.0) -> st.SearchStrategy[list[float]]:
    return st.lists(st.floats(lo, hi), min_size=n, max_size=n)


THETA0 = [0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0]

TABLES: dict[str, dict[str, st.SearchStrategy[Any]]] = {
    "robot": {
        "name": pick(*["comau_smart_six"] * 6, "ur5", "ur5", "comau"),
        "q0": st.one_of(st.just(THETA0), vec(6, -3.0, 3.0), vec(5), pick([0.0] * 6, [100.0] * 6)),
        "frame": pick("tool", "tool", "tool", "tool0"),
    },
    "time": {
        "horizon": pick(0.01, 0.02, 0.03, 0.05, 0.1),
        "step": pick(0.001, 0.002, 0.005, 0.01, 0.003, 0.0007, 1e-12),
    },
    "trajectory": {
        "kind": pick("paper", "csv", "csv", "npz"),
        "path": pick("ref.csv", "ref.csv", "missing.csv", "ref.npz", "."),
        "sign": pick("start", "data"),
        "center": st.one_of(vec(3, -2.0, 2.0), pick([0.99707, 0.1, 1.075])),
        "amplitude": pick(0.1, 0.0, 0.5, 10.0),
        "orientation_offset": pick(
            [1.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.5], [0.0, 1.0, 0.0, 0.0]
        ),
    },
    "weights": {
        "s": pick(0.0, 1.0, [0.0] * 8, 100.0),
        "q": pick(1.0, [[0.0, 0.001], [0.01, 1.0]], [1.0] * 8, [[0.0, 1.0]], 0.0),
        "r": pick(0.001, 0.1, 1e-6, 1e-9, [0.01] * 8, [[0.0, 0.1], [0.02, 0.001]]),
    },
    "controller": {
        "kind": pick("lqr", "k", "kff"),
        "k": pick(10.0, 1.0, 1e3, 1e200),
        "solver": pick("euler", "rk4", "lsoda"),
        "feedforward": pick("current", "desired"),
        "threshold": pick(0.01, 0.0, 1.0),
        "damping": pick(0.01, 0.0, 1.0),
    },
    "disturbance": {
        "linear": st.one_of(vec(3), pick([0.0, 0.0, 0.0])),
        "angular": st.one_of(vec(3), pick([0.0, 0.0, 0.0])),
        "modelled": pick(True, False),
    },
    "limits": {
        "enforce": pick(True, False),
        "velocity": st.one_of(pick(True, False, [1.0] * 6), vec(6, 0.1, 10.0)),
        "velocity_scale": pick(1.0, 0.5, 2.0),
        "position": pick(True, False),
        "lower": st.one_of(vec(6, -7.0, 0.0), pick([-1.0] * 6)),
        "upper": st.one_of(vec(6, 0.0, 7.0), pick([1.0] * 6)),
    },
    "posture": {"gain": pick(1.0, 0.0, 5.0), "q_home": st.one_of(vec(6, -3, 3), pick(THETA0))},
}


@st.composite
def scenario_text(draw: st.DrawFn) -> str:
    """A TOML scenario: a random subset of tables and keys, now and then a stray one."""
    tables: dict[str, dict[str, Any]] = {}
    names = draw(st.lists(st.sampled_from(list(TABLES)), unique=True, max_size=len(TABLES)))
    # (hypothesis favours the ends of a range: the rare cases are a value in the middle)
    if draw(st.integers(0, 9)) != 7:
        names = ["robot", "time", *[n for n in names if n not in ("robot", "time")]]
    # how often a value is anything at all rather than one of the key's own: half of the
    # files have none such, so that many runs get through the parser into the closed loop
    wild = draw(st.sampled_from([0, 0, 0, 1, 3, 10]))
    for name in names:
        keys = TABLES[name]
        chosen = draw(st.lists(st.sampled_from(list(keys)), unique=True, max_size=len(keys)))
        if name == "robot" and "name" not in chosen and draw(st.integers(0, 9)) != 7:
            chosen.append("name")
        tables[name] = {
            key: draw(anything()) if draw(st.integers(1, 20)) <= wild else draw(keys[key])
            for key in chosen
        }
    if "time" in tables:  # keep every run short: the horizon is always one of the tiny ones
        horizons = [0.01, 0.02, 0.02, 0.05, 0.05, 0.1, -1.0, "1"]
        tables["time"]["horizon"] = draw(st.sampled_from(horizons))
    elif "robot" in tables:
        tables["time"] = {"horizon": 0.02}
    if draw(st.integers(0, 39)) == 17:
        target = draw(st.sampled_from([*names, "extra"]))
        tables.setdefault(target, {})[draw(st.text(min_size=1, max_size=6))] = draw(anything())
    if tables.get("robot", {}).get("name") == "ur5" and "q0" not in tables["robot"]:
        tables["robot"]["q0"] = [0.0, -1.2, 1.6, -1.9, -1.57, 0.3]
    return "".join(f"[{toml_key(n)}]\n" + toml_table(t) for n, t in tables.items())


def toml_key(key: str) -> str:
    return json.dumps(key, ensure_ascii=False)  # a quoted key is always valid TOML


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def toml_table(t: dict[str, Any]) -> str:
    return "".join(f"{toml_key(k)} = {toml_value(v)}\n" for k, v in t.items())


CSV_HEADER = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]


@st.composite
def csv_text(draw: st.DrawFn) -> str:
    """A reference CSV: mostly a smooth valid one, with rows, cells or the header broken."""
    n = draw(st.one_of(st.integers(6, 12), st.integers(0, 12)))
    t = np.linspace(0.0, draw(st.sampled_from([0.1, 1.0, 0.05, 0.01])), max(n, 1))
    angle = draw(st.floats(0.0, 2 * math.pi)) + 0.5 * t
    quat = np.stack([np.cos(angle / 2), 0 * t, np.sin(angle / 2), 0 * t], axis=1)
    quat *= np.where(draw(st.lists(st.booleans(), min_size=len(t), max_size=len(t))), -1, 1)[
        :, None
    ]
    pos = np.array([0.9, 0.1, 1.0]) + 0.05 * np.stack([np.cos(t), np.sin(t), t], axis=1)
    rows: list[list[str]] = [
        [repr(float(x)) for x in (ti, *p, *q)] for ti, p, q in zip(t, pos, quat, strict=True)
    ]
    header = list(CSV_HEADER)
    if draw(st.integers(0, 4)) == 2:
        header = draw(st.permutations(header))
    for _ in range(draw(st.sampled_from([0, 0, 0, 0, 1, 1, 2, 3]))):
        kind = draw(st.sampled_from(["cell", "row", "header", "blank", "dup"]))
        if kind == "cell" and rows:
            i = draw(st.integers(0, len(rows) - 1))
            j = draw(st.integers(0, 7)) % max(1, len(rows[i]))
            cell = st.sampled_from(["nan", "inf", "-inf", "", "x", "1e999", "0", "-1", "2"])
            rows[i][j : j + 1] = [draw(st.one_of(cell, st.text(max_size=4)))]
        elif kind == "row" and rows:
            i = draw(st.integers(0, len(rows) - 1))
            rows[i] = rows[i][: draw(st.integers(0, 9))]
        elif kind == "header":
            header[draw(st.integers(0, 7))] = draw(st.sampled_from(["T", "w", "", "qw", "time"]))
        elif kind == "blank":
            rows.insert(draw(st.integers(0, len(rows))), [])
        elif kind == "dup" and rows:
            i = draw(st.integers(0, len(rows) - 1))
            rows.insert(i, list(rows[i]))
    body = "\n".join(",".join(r) for r in [header, *rows])
    return body if draw(st.booleans()) else body + "\n"


def _gist(err: str) -> str:
    """The kind of an error message, for ``--hypothesis-show-statistics``."""
    last = re.split(r"(?:s\.toml|ref\.csv):? ", err)[-1]
    return re.sub(r"-?\d[\d.eE+-]*", "#", last)[:70]


def check_cli(folder: Path, args: list[str]) -> None:
    """The contract: exit 0 with finite outputs, or 1/2 with one error line and no files."""
    before = sorted(p.name for p in folder.iterdir())
    out_npz, out_csv = folder / "t.npz", folder / "t.csv"
    result = CliRunner().invoke(
        app, [*args, "--json", "--quiet", "--out", str(out_npz), "--csv", str(out_csv)]
    )
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception  # a traceback: the bug the fuzzing is for
    err = result.stderr
    event(f"exit {result.exit_code} {_gist(err)}")
    assert "Traceback" not in err and "Traceback" not in result.stdout
    if result.exit_code == 0:
        document = json.loads(result.stdout)
        assert document["steps"] >= 1
        trace = Trace.load(out_npz)  # refuses non-finite arrays
        for name in ("q", "qdot", "h", "e", "u", "sigma_min"):
            assert np.all(np.isfinite(getattr(trace, name))), name
        table = np.loadtxt(out_csv, delimiter=",", skiprows=1, ndmin=2)
        assert table.shape[0] == trace.t.size and np.all(np.isfinite(table))
        assert all(math.isfinite(v) for v in document["metrics"].values())
        return
    assert result.exit_code in (1, 2), (result.exit_code, err)
    assert result.stdout == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dqlqr: error: ") and len(lines[0]) > 20, err
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written, nothing left


@FUZZ
@given(
    text=st.integers(0, 9).flatmap(lambda i: st.text(max_size=40) if i == 7 else scenario_text()),
    reference=csv_text(),
)
def test_any_scenario_file_succeeds_or_exits_with_one_error_line(text: str, reference: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "s.toml").write_text(text)
        (folder / "ref.csv").write_text(reference)
        check_cli(folder, ["simulate", str(folder / "s.toml")])


@FUZZ
@given(
    reference=csv_text(),
    controller=st.sampled_from(["lqr", "k", "kff"]),
    horizon=st.sampled_from(["0.01", "0.02", "0.05"]),
)
def test_any_csv_reference_succeeds_or_exits_with_one_error_line(
    reference: str, controller: str, horizon: str
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "ref.csv").write_text(reference)
        (folder / "s.toml").write_text(
            '[robot]\nname = "comau_smart_six"\n[time]\nhorizon = 0.01\n'
            '[trajectory]\nkind = "csv"\npath = "ref.csv"\n'
        )
        args = ["simulate", str(folder / "s.toml"), "--controller", controller]
        check_cli(folder, [*args, "--horizon", horizon])
