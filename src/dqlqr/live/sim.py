r"""The built-in simulated arm (``--arm sim``): a plant advanced by the wall clock.

:class:`SimArm` implements the arm protocol (:mod:`dqlqr.live.arm`) on the monotonic clock: its
time is the seconds since its first :meth:`~SimArm.read`, and between two reads the arm has
followed the held command for the time that really passed:

- kinematic (the paper's plant): ``q(t) = integrate(q(t_last), qdot (t - t_last))``, exact for
  a held velocity (``pin.integrate``);
- dynamic (:class:`dqlqr.loop.plant.DynamicPlant`, a scenario's ``[plant] kind = "dynamic"``):
  as many plant steps of its ``step`` as fit in the time passed (the rest carried to the next
  read), each the inner joint-velocity loop, the torque limits and ``pin.aba``; its time is
  then the plant's, whole plant steps.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqlqr.loop.plant import DynamicPlant

Array = NDArray[np.float64]


class SimArm:
    """A simulated arm on the wall clock (module docstring).

    Parameters
    ----------
    robot, q0
        The arm and its start configuration.
    plant
        A :class:`~dqlqr.loop.plant.DynamicPlant`, or None for the kinematic arm.
    duration
        With a dynamic plant: the longest run in seconds (its records are made for it).
    clock
        The clock, ``time.monotonic`` by default.
    """

    def __init__(
        self,
        robot: Any,
        q0: ArrayLike,
        *,
        plant: DynamicPlant | None = None,
        duration: float = 60.0,
        clock: Any = time.monotonic,
    ) -> None:
        self.robot = robot
        self.q = robot.check_q(q0, "q0").copy()
        self.plant = plant
        self.clock = clock
        self._qdot = np.zeros(robot.nv)
        self._t0: float | None = None
        self._last = 0.0
        self.stopped = False
        if plant is not None:
            n = int(np.ceil((duration + 1.0) / plant.step))
            plant.start(robot, self.q[None], plant.step, n)
            self._done = 0  # plant steps taken

    @classmethod
    def from_scenario(cls, scenario: Any, **options: Any) -> SimArm:
        """The scenario's arm at its ``q0``, on its plant (kinematic unless ``[plant]`` says)."""
        return cls(scenario.robot, scenario.q0, plant=scenario.plant, **options)

    def read(self) -> tuple[float, Array]:
        """The arm's time (s since the first read) and ``q`` after following the held command."""
        now = self.clock()
        if self._t0 is None:
            self._t0 = now
        t = now - self._t0
        if self.plant is None:
            dt = t - self._last
            if dt > 0.0:
                self.q = self.robot.advance(self.q, self._qdot * dt)
            self._last = t
            return t, self.q.copy()
        step = self.plant.step
        due = int(t / step)
        cmd = self._qdot[None]
        while self._done < due:
            self.plant.apply(cmd, step)
            self._done += 1
        self._last = self._done * step
        return self._last, self.plant.measured()[0].copy()

    def command(self, qdot: Array) -> None:
        """Hold ``qdot`` (nv,) from now on."""
        self._qdot = np.array(qdot, dtype=np.float64)

    def stop(self) -> None:
        """Zero velocity and hold (the kinematic arm stops at once; the dynamic one brakes
        through its velocity loop)."""
        self._qdot = np.zeros(self.robot.nv)
        self.stopped = True
