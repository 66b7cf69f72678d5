r"""Table I's integral norms of a closed-loop run, and a few more.

On the grid ``t_k = k tau`` (Riemann sums over ``[0, t_f)``, ``k = 0..N-1``):

- ``error``        = integral of ``||e(t)|| dt``            (Table I "Err.")
- ``velocity``     = integral of ``||u(t)|| dt``            (Table I "Vel."): ``u`` is the
  controller's task-space command before the pseudo-inverse
- ``acceleration`` = integral of ``||du/dt|| dt`` = ``sum_k ||u_k - u_{k-1}||`` with
  ``u_{-1} = 0`` (the jump from rest at ``t = 0`` counts). The paper does not define its
  "Acc." row and no natural reading reproduces its scale; this one keeps its order.
- ``final_error`` = ``||e(t_f)||``; ``peak_joint_speed`` = ``max_k max_i |qdot_i|`` (rad/s);
  ``error_after_1_5s`` = ``max ||e(t)||`` for ``t >= 1.5 s`` (when the run is that long);
  ``min_sigma`` = smallest singular value of ``N`` seen.
"""

from __future__ import annotations

from typing import Any


def metrics(trace: Any) -> dict[str, float]:
    """The integral norms of the module docstring for a :class:`dqlqr.simulate.Trace`."""
    import numpy as np  # here, so that ``import dqlqr`` stays light

    tau = float(trace.t[1] - trace.t[0])
    e = np.linalg.norm(trace.e, axis=1)
    u = np.linalg.norm(trace.u, axis=1)
    du = np.diff(trace.u[:-1], axis=0, prepend=np.zeros((1, 8)))
    late = trace.t >= 1.5 - 1e-12
    out = {
        "error": float(np.sum(e[:-1]) * tau),
        "velocity": float(np.sum(u[:-1]) * tau),
        "acceleration": float(np.sum(np.linalg.norm(du, axis=1))),
        "final_error": float(e[-1]),
        "peak_joint_speed": float(np.max(np.abs(trace.qdot[:-1]))),
        "min_sigma": float(np.min(trace.sigma_min)),
    }
    if np.any(late):
        out["error_after_1_5s"] = float(np.max(e[late]))
    return out
