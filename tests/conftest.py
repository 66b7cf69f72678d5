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
    """The five Section IV runs (about 6 s), shared by the tests that read them."""
    from dqlqr import paper

    return paper.run()
