"""References that fold an arm into itself: the tool's pose along a joint-space line from the
arm's home into a configuration where two of its links overlap (found by coal's distances)."""

from __future__ import annotations

import numpy as np

from dqlqr.dualquat import rotation, translation
from dqlqr.trajectory import SampledTrajectory

#: Per arm, the joint offsets from its home that fold it into itself: the Panda's hand into
#: its base (joint 2 forward, elbow bent), the UR5's upper arm into its wrist (elbow closed).
FOLDS = {
    "panda": (0.0, 1.35, 0.0, -0.6, 0.0, 0.0, 0.0),
    "ur5": (0.0, 0.0, 1.4, 0.0, 0.0, 0.0),
}


def folding_reference(robot, fold=None, duration: float = 1.0, n: int = 41):
    """The tool's poses along ``home + s(t) fold``, ``s`` a smooth step from 0 to 1 over
    ``duration`` s, then held (as a sampled trajectory of ``n`` samples to ``1.5 duration``)."""
    home = np.asarray(robot.home, dtype=np.float64)
    dq = np.asarray(FOLDS[robot.name] if fold is None else fold, dtype=np.float64)
    t = np.linspace(0.0, 1.5 * duration, n)
    x = np.clip(t / duration, 0.0, 1.0)
    s = x * x * (3.0 - 2.0 * x)
    h = np.array([robot.pose(home + si * dq) for si in s])
    return SampledTrajectory(t, translation(h), rotation(h), source=f"{robot.name} fold")
