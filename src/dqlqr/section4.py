"""The paper's experiment (Section IV), its settings written once.

Every module that needs one of these numbers (the COMAU's home, the paper scenario's defaults,
``Weights.paper``, the Table I reproduction) reads it here. What the paper does not print, and
how it was read, is in the documentation's "What the paper leaves out"
(``docs/explanation/paper-gaps.md``).
"""

from __future__ import annotations

import math

#: The start configuration of Section IV (rad): 0.36 m and 180 degrees from the reference.
THETA0 = (0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0)
#: The horizon ``t_f`` (s).
HORIZON = 3.0
#: The step of Table I's reading (s): 300 steps (the Acc. row pins it).
STEP = 0.01
#: The step of the first reading (s), the paper scenario's and the speed benchmarks' grid.
STEP_1MS = 0.001
#: ``Q(t) = q(t) I8``: ``q = 0.001`` up to 0.5 s, linear to 1 at 1 s, 1 after ((t, q) knots).
Q_KNOTS = ((0.0, 0.001), (0.5, 0.001), (1.0, 1.0))
#: The LQR weight of the paper scenario, ``R = r I8`` (Table I's third column).
R = 0.001
#: The three LQR columns of Table I.
R_VALUES = (0.1, 0.05, 0.001)
#: The gain of K and K+FF, ``K = k I8``.
K_GAIN = 10.0
#: K+FF's feed-forward in Table I's reading: ``vec(h_d^* dh_d)``.
FEEDFORWARD = "desired"
