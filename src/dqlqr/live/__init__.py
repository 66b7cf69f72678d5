"""The live loop: the controller on an arm's clock.

:mod:`.arm` is the protocol an arm implements (``read() -> (t, q)``, ``command(qdot)``,
``stop()``) and the registry of built-in arms.
"""

from dqlqr.live.arm import ARMS, Arm, make_arm

__all__ = ["ARMS", "Arm", "make_arm"]
