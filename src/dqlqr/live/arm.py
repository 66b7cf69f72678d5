r"""The arm protocol of the live loop: what :func:`dqlqr.live.run` talks to, one arm, its clock.

An arm is any object with three methods (a :class:`typing.Protocol`, no base class needed):

- ``read() -> (t, q)``: the arm's time ``t`` in seconds (its own clock: the controller is asked
  at this time, so a jittery period is played at its real times) and the measured joint
  positions ``q`` (nq,);
- ``command(qdot)``: send the joint-velocity command ``qdot`` (nv,) in rad/s, held by the arm
  until the next command (zero-order hold). It must not block for long: the loop calls it once
  per period, right after computing it;
- ``stop()``: zero velocity and hold (a controlled stop). The loop calls it once when it ends,
  normally or not, after a last ``command(zeros)``.

Per cycle the loop calls ``read``, computes, then ``command``; an arm only reads and writes,
the loop does the rest: it checks the arm's time and joints, bounds every command by the
URDF's velocity limits, and ends every run, normal or not, in one safe stop (zero, then
``stop()``). Anything raised by the three (``KeyboardInterrupt`` and ``SystemExit`` too) ends
the run safely (:mod:`dqlqr.live.runner`). Optionally an arm may have ``records() -> {name:
array}``, one row per ``read``, asked once after the stop and kept in the trace's records (the
MuJoCo arm's contacts). A real robot's adapter wraps its
joint-velocity interface: UR RTDE ``speedJ``, Franka's joint velocity mode, a ros2_control
velocity controller (``docs/howto/live-loop.md`` shows one). The built-in arms are registered
in :data:`ARMS` by name (``dqlqr run --arm NAME``); only arms that are tested ship.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import InputError

Array = NDArray[np.float64]


@runtime_checkable
class Arm(Protocol):
    """A robot arm behind a joint-velocity interface, on its own clock (module docstring)."""

    def read(self) -> tuple[float, Array]:
        """The arm's time in seconds and its joint positions ``(nq,)``."""
        ...

    def command(self, qdot: Array) -> None:
        """Hold the joint velocities ``qdot (nv,)`` until the next command."""
        ...

    def stop(self) -> None:
        """Zero velocity and hold."""
        ...


#: The built-in arms by name: ``"module:callable"``, imported only when asked for (so an arm
#: with a heavy dependency, MuJoCo, costs nothing to the others). The callable is called as
#: ``factory(scenario, duration=seconds)`` (the longest the run will be) and returns an
#: :class:`Arm`.
ARMS: dict[str, str] = {
    "sim": "dqlqr.live.sim:SimArm.from_scenario",
    "mujoco": "dqlqr.loop.mujoco:live_arm",
    "ros2": "dqlqr.live.ros2:live_arm",
}


def make_arm(name: str, scenario: Any, **options: Any) -> Arm:
    """The built-in arm ``name`` (a key of :data:`ARMS`) for ``scenario``.

    Raises
    ------
    InputError
        ``arm: ...`` naming the arms that exist, for an unknown name.
    """
    target = ARMS.get(name)
    if target is None:
        raise InputError.about(
            "arm",
            f"expected one of {', '.join(sorted(ARMS))}, got {name!r}",
            value=name,
            expected=", ".join(sorted(ARMS)),
        )
    module, _, attr = target.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    arm = obj(scenario, **options)
    if not isinstance(arm, Arm):
        raise InputError.about("arm", f"{target} returned {type(arm).__name__}, not an arm")
    return arm
