r"""Table I's integral norms of a closed-loop run, and a few more.

On the grid ``t_k = k tau``, ``k = 0..N`` (Riemann sums over ``[0, t_f)``, the samples
``k = 0..N-1``), with ``u_k`` the controller's task-space command before the pseudo-inverse:

- ``error``             = ``tau sum_{k=0}^{N-1} ||e_k||``, the integral of ``||e(t)|| dt``
  (Table I "Err.")
- ``velocity``          = ``tau sum_{k=0}^{N-1} ||u_k||``, the integral of ``||u(t)|| dt``
  (Table I "Vel.")
- ``speed_variation``   = ``tau sum_{k=1}^{N-1} | ||u_k|| - ||u_{k-1}|| |``: the step times the
  total variation of the speed ``||u||`` that ``velocity`` sums, with no jump from rest at
  ``t = 0`` (Table I "Acc.": MATLAB's ``sum(abs(diff(norm_u))) * tau``, a derivative whose
  ``/ tau`` was left out, so it scales with the step; it reproduces the paper's at 10 ms)
- ``command_variation`` = ``sum_{k=0}^{N-1} ||u_k - u_{k-1}||`` with ``u_{-1} = 0``, the
  integral of ``||du/dt|| dt`` including the jump from rest at ``t = 0`` (a step-independent
  measure of how much the command moves; not a row of Table I)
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
        "speed_variation": float(np.sum(np.abs(np.diff(u[:-1]))) * tau),
        "command_variation": float(np.sum(np.linalg.norm(du, axis=1))),
        "final_error": float(e[-1]),
        "peak_joint_speed": float(np.max(np.abs(trace.qdot[:-1]))),
        "min_sigma": float(np.min(trace.sigma_min)),
    }
    if np.any(late):
        out["error_after_1_5s"] = float(np.max(e[late]))
    return out
