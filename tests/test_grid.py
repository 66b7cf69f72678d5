"""The one time grid: checks, times, chunks; errors carry their fields."""

from __future__ import annotations

import numpy as np
import pytest

from dqlqr.errors import InputError
from dqlqr.grid import MAX_STEPS, Grid, chunks, time_grid


def test_grid_times_and_horizon():
    g = Grid.of(3.0, 0.01)
    assert (g.n, g.step, g.horizon) == (300, 0.01, 3.0)
    np.testing.assert_array_equal(g.t, np.arange(301) * 0.01)
    np.testing.assert_array_equal(time_grid(3.0, 0.01), g.t)


@pytest.mark.parametrize(
    ("horizon", "step", "key"),
    [
        (3.0, 0.0, "step"),
        (3.0, float("nan"), "step"),
        (-1.0, 0.001, "horizon"),
        (1.0, 0.3, "step"),
        (1.0, 1.0 / (MAX_STEPS + 10), "step"),
    ],
)
def test_bad_grids_name_their_key(horizon, step, key):
    with pytest.raises(InputError) as info:
        Grid.of(horizon, step)
    assert info.value.key == key
    assert str(info.value) == f"{key}: {info.value.reason}"


def test_chunks_cover_the_range_once():
    parts = list(chunks(10_000, size=4096))
    assert [(p.start, p.stop) for p in parts] == [(0, 4096), (4096, 8192), (8192, 10_000)]
    assert list(chunks(0)) == []
