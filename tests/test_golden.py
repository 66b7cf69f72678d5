"""Changes keep `reproduce`'s numbers: both readings equal their recorded rows to 1e-12.

- ``reproduce_golden_10ms.json``: the default, 10 ms reading (issue 13), recorded when it
  became the default; its ``acceleration`` is the speed variation, Table I's "Acc.".
- ``reproduce_golden.json``: the first reading, ``--step 0.001 --feedforward current`` with the
  Euler finite difference, recorded before the speed work (issue 6) and unchanged since; its
  ``command_variation`` is the integral of ``||du/dt||`` (this file's ``acceleration`` before
  issue 13 renamed the key, same numbers). The batched loop (issue 10) is held to it.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dqlqr import paper

DATA = Path(__file__).parent / "data"
GOLDEN_10MS = json.loads((DATA / "reproduce_golden_10ms.json").read_text())
GOLDEN_1MS = json.loads((DATA / "reproduce_golden.json").read_text())


def check(rows, golden, keys):
    assert len(rows) == len(golden["rows"])
    for ours, want in zip(rows, golden["rows"], strict=True):
        assert (ours["controller"], ours["gain"]) == (want["controller"], want["gain"])
        for key in keys:
            assert ours[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key


def test_the_10ms_reading_is_unchanged(paper_traces):
    keys = ("error", "velocity", "acceleration", "command_variation", "final_error")
    check(paper.rows(paper_traces), GOLDEN_10MS, (*keys, "peak_joint_speed"))


def test_the_1ms_reading_is_unchanged(paper_traces_1ms):
    keys = ("error", "velocity", "command_variation", "final_error", "peak_joint_speed")
    check(paper.rows(paper_traces_1ms), GOLDEN_1MS, keys)


def test_the_1ms_reading_is_3000_euler_steps_with_the_literal_feedforward(paper_traces_1ms):
    """``reproduce(step=0.001, feedforward="current")`` is that run: 3000 steps, Euler, h*."""
    for case, trace in paper_traces_1ms.items():
        assert trace.t.size == 3001 and trace.step == pytest.approx(0.001)
        if case.controller == "lqr":
            assert trace.meta["controller"]["solver"] == "euler"
        if case.controller == "kff":
            assert trace.meta["controller"]["feedforward"] == "current"
