"""Shared fixtures: robots are loaded once per session (Pinocchio parsing is the slow part)."""

from __future__ import annotations

import math

import pytest
from threadpoolctl import threadpool_limits

THETA0 = (0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0)


@pytest.fixture(scope="session", autouse=True)
def _one_blas_thread():
    """Small-matrix numpy is 10-100x slower with OpenBLAS threads on this 2-core machine."""
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="session")
def comau():
    import dqlqr

    return dqlqr.load_robot("comau_smart_six")


@pytest.fixture(scope="session")
def paper_traces():
    """The five Section IV runs of the 10 ms reading (300 steps each), shared by the tests."""
    from dqlqr import paper

    return paper.run()


@pytest.fixture(scope="session")
def paper_traces_1ms():
    """The five Section IV runs of the first reading: 1 ms (3000 steps), K+FF from ``h``."""
    from dqlqr import paper

    return paper.run(step=paper.STEP_1MS, feedforward="current")
