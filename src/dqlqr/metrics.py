r"""Table I's integral norms of a closed-loop run, and a few more.

On the grid ``t_k = k tau``, ``k = 0..N`` (Riemann sums over ``[0, t_f)``, the samples
``k = 0..N-1``; a live run's trace, on the arm's times, weighs each sample by its interval
``t_{k+1} - t_k`` instead of ``tau``), with ``u_k`` the controller's task-space command before
the pseudo-inverse:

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
- ``peak_command_rate`` = ``max_{k=0}^{N-1} ||u_k - u_{k-1}|| / tau`` over the same samples
  (``/ (t_k - t_{k-1})`` on a live run's times, ``tau`` at ``k = 0``): the largest rate of the
  command, 1/s (its jump from rest at ``t = 0`` included). ``u_{-1}`` is zero, or the trace's
  ``meta["u_start"]`` (a run that started from a moving command: the rate law's state)
- ``final_error`` = ``||e(t_f)||``; ``peak_joint_speed`` = ``max_k max_i |qdot_i|`` (rad/s);
  ``error_after_1_5s`` = ``max ||e(t)||`` for ``t >= 1.5 s`` (when the run is that long);
  ``min_sigma`` = smallest singular value of ``N`` seen.

For a run on the dynamic plant (:class:`dqlqr.loop.plant.DynamicPlant`; the trace has its records,
``tau`` among them), :func:`dynamic_metrics` adds, on the same grid:

- ``torque``               = integral of ``||tau(t)|| dt`` (N m s), ``tau`` at each period's start
- ``peak_torque_ratio``    = ``max_t max_i |tau_i(t)| / effort_i`` over every plant sub-step
  (1 at a torque limit; above 1 only when limits are off)
- ``saturated_fraction``   = the fraction of control periods in which a torque limit clipped
- ``torque_variation``     = integral of ``||d tau / dt|| dt`` (N m), summed over the plant
  sub-steps, from the holding torque ``g(q_0)`` of the arm at rest before ``t = 0``
- ``joint_acceleration``   = integral of ``||qddot(t)|| dt`` (rad/s), and
  ``peak_joint_acceleration`` = ``max_t max_i |qddot_i(t)|`` (rad/s^2), both sampled at each
  period's start
"""

from __future__ import annotations

from typing import Any


def metrics(trace: Any) -> dict[str, float]:
    """The integral norms of the module docstring for a :class:`dqlqr.loop.Trace`."""
    import numpy as np  # here, so that ``import dqlqr`` stays light

    tau = float(trace.t[1] - trace.t[0])
    e = np.linalg.norm(trace.e, axis=1)
    u = np.linalg.norm(trace.u, axis=1)
    u_start = (getattr(trace, "meta", None) or {}).get("u_start")
    before = np.zeros((1, 8)) if u_start is None else np.asarray(u_start, dtype=float)[None]
    du = np.diff(trace.u[:-1], axis=0, prepend=before)
    jumps = np.linalg.norm(du, axis=1)
    late = trace.t >= 1.5 - 1e-12
    dt = np.diff(trace.t)
    if np.all(np.abs(dt - tau) <= 1e-9 * tau):  # the grid
        error, velocity = float(np.sum(e[:-1]) * tau), float(np.sum(u[:-1]) * tau)
        variation = float(np.sum(np.abs(np.diff(u[:-1]))) * tau)
        peak_rate = float(np.max(jumps)) / tau
    else:  # a live run's own times: each sample weighs the interval it starts
        error, velocity = float(np.dot(e[:-1], dt)), float(np.dot(u[:-1], dt))
        variation = float(np.dot(np.abs(np.diff(u[:-1])), dt[1:]))
        # a command's rate over the arm's time since the sample before; where the arm's time
        # did not move (an arm that got no new state in a period, ROS 2's), over the loop's
        # period: the command still changed a period after the one before
        clock = (getattr(trace, "meta", None) or {}).get("clock") or {}
        period = 1.0 / float(clock["rate"]) if clock.get("rate") else tau
        spans = np.concatenate(([period], dt[:-1]))
        spans[spans <= 0.0] = period
        peak_rate = float(np.max(jumps / spans))
    out = {
        "error": error,
        "velocity": velocity,
        "speed_variation": variation,
        "command_variation": float(np.sum(jumps)),
        "peak_command_rate": peak_rate,
        "final_error": float(e[-1]),
        "peak_joint_speed": float(np.max(np.abs(trace.qdot[:-1]))),
        "min_sigma": float(np.min(trace.sigma_min)),
    }
    if np.any(late):
        out["error_after_1_5s"] = float(np.max(e[late]))
    records = getattr(trace, "records", None) or {}
    if "tau" in records:
        effort = (trace.meta.get("plant") or {}).get("effort")
        out.update(dynamic_metrics(trace.t, records, effort))
    return out


def dynamic_metrics(t: Any, records: dict[str, Any], effort: Any = None) -> dict[str, float]:
    """The dynamic plant's metrics of the module docstring from one run's records (``(K, ...)``
    arrays ``tau``, ``qddot``, ``tau_peak``, ``tau_variation``, ``saturated``) and the URDF's
    ``effort`` (nv,) (no ``peak_torque_ratio`` without a positive effort for every joint)."""
    import numpy as np

    tau_step = float(t[1] - t[0])
    tau = np.asarray(records["tau"])[:-1]
    qddot = np.asarray(records["qddot"])[:-1]
    out = {
        "torque": float(np.sum(np.linalg.norm(tau, axis=1)) * tau_step),
        "saturated_fraction": float(np.mean(np.asarray(records["saturated"])[:-1])),
        "torque_variation": float(np.sum(np.asarray(records["tau_variation"])[:-1])),
        "joint_acceleration": float(np.sum(np.linalg.norm(qddot, axis=1)) * tau_step),
        "peak_joint_acceleration": float(np.max(np.abs(qddot))),
    }
    if effort is not None:
        eff = np.asarray(effort, dtype=np.float64)
        if np.all(np.isfinite(eff) & (eff > 0)):
            peak = np.asarray(records["tau_peak"])[:-1]
            out["peak_torque_ratio"] = float(np.max(peak / eff))
    return out


def contact_summary(t: Any, records: dict[str, Any]) -> dict[str, Any] | None:
    """The contacts of one run on the mujoco plant, from its records ``contacts`` (``(K,)``,
    the most contacts at a plant step of each control period) and ``penetration`` (``(K,)``,
    m): ``{"count"``: the control periods with a contact, ``"first_time"``: ``t_k`` of the
    first one (None without), ``"max_penetration"``: the deepest, m``}``; None for a run
    without these records (another plant)."""
    import numpy as np

    if "contacts" not in records:
        return None
    touching = np.flatnonzero(np.asarray(records["contacts"]) > 0)
    return {
        "count": int(touching.size),
        "first_time": float(np.asarray(t)[touching[0]]) if touching.size else None,
        "max_penetration": float(np.max(np.asarray(records["penetration"]), initial=0.0)),
    }
