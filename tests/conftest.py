"""Shared fixtures: robots are loaded once per session (Pinocchio parsing is the slow part)."""

from __future__ import annotations

import math

import pytest
from threadpoolctl import threadpool_limits

THETA0 = (0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0)

#: pyproject's ``-n 2 --dist loadgroup``: each test file runs whole on one pytest-xdist worker,
#: in its own order (its module fixtures and files shared by its tests as in a serial run),
#: and these files share a group, run one after another: the Dask tests count the machine's
#: ``distributed`` processes (another worker's local cluster would be counted), and the live
#: loops keep a wall clock (two at once would stall each other on two cores).
XDIST_GROUPS = {
    "test_cluster.py": "dask",
    "test_live.py": "wall_clock",
    "test_mujoco_live.py": "wall_clock",
    "test_ros2.py": "wall_clock",
}
#: The slowest files first (``--no-loadscope-reorder``: groups go to the workers in the order
#: of the items), so that the two workers end together; the others follow in collection order.
SLOWEST_FIRST = (
    "test_first_hour.py",
    "test_first_hour_two.py",
    "test_robustness.py",
    "test_sweep.py",
    "test_mujoco.py",
    "test_cluster.py",
    "test_plant.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        group = XDIST_GROUPS.get(item.path.name, item.path.name)
        item.add_marker(pytest.mark.xdist_group(group))
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: files keep order


@pytest.fixture(scope="session", autouse=True)
def _ctrl_c_reaches_child_commands():
    """Ctrl-C, as the tests that press it send it, must reach the child ``dqlqr``: a process
    started with SIGINT ignored (a background job of a shell without job control, as CI may
    start this suite) passes the ignoring on to its children, and Python then never raises
    KeyboardInterrupt in them. With Python's own handler here, in pytest's process and in each
    xdist worker, children start with SIGINT's default disposition whatever started pytest."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():  # pragma: no cover
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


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
