"""dqlqr: dual quaternion linear-quadratic optimal trajectory tracking for robot arms.

The public names below are imported lazily, so ``import dqlqr`` (and ``dqlqr --help``) stays
fast: Pinocchio, scipy and matplotlib load only when something needs them.

>>> import dqlqr
>>> robot = dqlqr.load_robot("comau_smart_six")
>>> scn = dqlqr.load_scenario("paper")
>>> schedule = dqlqr.plan(scn.trajectory, scn.weights, horizon=scn.horizon, step=scn.step)
>>> trace = dqlqr.simulate(robot, scn.q0, scn.trajectory, dqlqr.LQRController(schedule),
...                        horizon=scn.horizon, step=scn.step)
>>> dqlqr.metrics(trace)["error"]  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# Eager, because the submodules ``dqlqr.metrics``, ``dqlqr.cost`` and ``dqlqr.optimality`` would
# otherwise shadow the functions of the same names as soon as anything imports them (this loads
# numpy, not Pinocchio, scipy, matplotlib or Crocoddyl).
from dqlqr.cost import cost
from dqlqr.errors import DqlqrError
from dqlqr.loop import simulate
from dqlqr.metrics import metrics
from dqlqr.optimality import optimality
from dqlqr.version import __version__

_LAZY = {
    "load_robot": "dqlqr.robot",
    "Robot": "dqlqr.robot",
    "Trajectory": "dqlqr.trajectory",
    "PaperTrajectory": "dqlqr.trajectory",
    "Weights": "dqlqr.weights",
    "plan": "dqlqr.planner",
    "Schedule": "dqlqr.planner",
    "Controller": "dqlqr.control",
    "LQRController": "dqlqr.control",
    "ProportionalController": "dqlqr.control",
    "FeedforwardController": "dqlqr.control",
    "Pseudoinverse": "dqlqr.control",
    "BaseDrift": "dqlqr.disturbance",
    "Trace": "dqlqr.loop",
    "simulate_many": "dqlqr.loop",
    "KinematicPlant": "dqlqr.loop",
    "DynamicPlant": "dqlqr.loop",
    "plan_many": "dqlqr.planner",
    "load_scenario": "dqlqr.scenario",
    "Scenario": "dqlqr.scenario",
    "sweep": "dqlqr.studies.sweep",
    "SweepTable": "dqlqr.studies.results",
    "TrackingCost": "dqlqr.cost",
    "Optimality": "dqlqr.optimality",
    "StreamingReference": "dqlqr.streaming",
}
_SUBMODULES = {
    "dualquat",
    "robot",
    "trajectory",
    "weights",
    "planner",
    "control",
    "disturbance",
    "loop",
    "sign",
    "grid",
    "metrics",
    "ocp",
    "paper",
    "scenario",
    "errors",
    "studies",
    "viz",
    "live",
    "streaming",
    "hermite",
}

__all__ = ["DqlqrError", "__version__", "cost", "metrics", "optimality", "simulate", *_LAZY]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ imports lazily
    from dqlqr.control import Controller as Controller
    from dqlqr.control import FeedforwardController as FeedforwardController
    from dqlqr.control import LQRController as LQRController
    from dqlqr.control import ProportionalController as ProportionalController
    from dqlqr.control import Pseudoinverse as Pseudoinverse
    from dqlqr.cost import TrackingCost as TrackingCost
    from dqlqr.disturbance import BaseDrift as BaseDrift
    from dqlqr.loop import Trace as Trace
    from dqlqr.loop import simulate_many as simulate_many
    from dqlqr.loop.plant import DynamicPlant as DynamicPlant
    from dqlqr.loop.plant import KinematicPlant as KinematicPlant
    from dqlqr.optimality import Optimality as Optimality
    from dqlqr.planner import Schedule as Schedule
    from dqlqr.planner import plan as plan
    from dqlqr.planner import plan_many as plan_many
    from dqlqr.robot import Robot as Robot
    from dqlqr.robot import load_robot as load_robot
    from dqlqr.streaming import StreamingReference as StreamingReference
    from dqlqr.studies.results import SweepTable as SweepTable
    from dqlqr.studies.sweep import sweep as sweep
    from dqlqr.trajectory import PaperTrajectory as PaperTrajectory
    from dqlqr.trajectory import Trajectory as Trajectory
    from dqlqr.weights import Weights as Weights


def __dir__() -> list[str]:
    """The public API (also the lazily imported names and submodules), for ``dir(dqlqr)``."""
    return sorted({*globals(), *_LAZY, *_SUBMODULES})


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f"dqlqr.{name}")
    raise AttributeError(f"module 'dqlqr' has no attribute {name!r}")
