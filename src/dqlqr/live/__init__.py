"""The live loop: the controller on an arm's clock.

:mod:`.arm` is the protocol an arm implements (``read() -> (t, q)``, ``command(qdot)``,
``stop()``) and the registry of built-in arms; :mod:`.sim` the simulated arm on the wall clock;
:mod:`.runner` the clocked loop with its timing records and safety behaviour (:func:`run`).
"""

from dqlqr.live.arm import ARMS, Arm, make_arm
from dqlqr.live.runner import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, LiveRun, run
from dqlqr.live.sim import SimArm

__all__ = [
    "ARMS",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "Arm",
    "LiveRun",
    "SimArm",
    "make_arm",
    "run",
]
