"""Speed-ups change no result: `reproduce`'s numbers equal those recorded before them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dqlqr import paper

GOLDEN = json.loads((Path(__file__).parent / "data" / "reproduce_golden.json").read_text())


def test_reproduce_numbers_are_unchanged(paper_traces):
    rows = paper.rows(paper_traces)
    assert len(rows) == len(GOLDEN["rows"])
    for ours, golden in zip(rows, GOLDEN["rows"], strict=True):
        assert (ours["controller"], ours["gain"]) == (golden["controller"], golden["gain"])
        for key in ("error", "velocity", "acceleration", "final_error", "peak_joint_speed"):
            assert ours[key] == pytest.approx(golden[key], rel=1e-12, abs=1e-12), key
