r"""Sweeps: many runs of one scenario over a grid of keys and start configurations.

A sweep is the product grid of its axes (``weights.r = log:1e-4:1:50``, ``controller.kind =
lqr,k,kff``, ...) times ``starts + 1`` start configurations per grid point. A key a run's
controller does not use (``weights.*``, ``controller.solver`` and ``disturbance.modelled`` for
K and K+FF; ``controller.k`` for LQR; ``controller.feedforward`` but for K+FF) does not
multiply that controller's runs: it is left empty in its row. The runs are numbered
``run = point * (starts + 1) + start``, in the order of the grid (the first axis varying
slowest); start 0 is the scenario's ``q0`` itself, start ``j >= 1`` is

    ``q_j = lo + u_j (hi - lo)``,  ``lo = max(q0 - spread, q_min)``,
    ``hi = min(q0 + spread, q_max)``,

with ``u_j`` uniform on ``[0, 1]^nq`` from ``numpy.random.default_rng(seed)`` (the same
``u_j`` at every grid point), so the starts are uniform within ``+-spread`` of ``q0`` and
inside the joint limits.

Runs of one robot on one time grid (same reference, disturbance, limits, posture) form a
group; each group is cut into batches of ``batch_size`` runs, and a batch is one call of
:func:`dqlqr.simulate_many` (``errors="return"``) after one :func:`dqlqr.plan_many` for its
LQR runs (per solver). A run that cannot be planned, is refused or diverges is a row whose
``status`` says why; the sweep goes on.

The results file is CSV, one row per run, columns ``run``, the swept keys as given, ``start``,
every metric of :func:`dqlqr.metrics.metrics` under its name (the ones ``dqlqr simulate
--json`` reports), and ``status``. Floats are written with ``repr`` (they read back to the same
bits), and a run gives the same bits whatever runs share its batch (the batched loop's
arithmetic is row by row the same for any batch), so the file is the same bit for bit whatever
the batch size and wherever and in whatever order the batches ran (one process, a local
cluster, a scheduler, interrupted and resumed). The file is rewritten, atomically, after each
completed batch; beside it ``<file>.sweep.json`` records which sweep it holds.
Running the same sweep again with the same output resumes it (only the missing runs run, and
the file ends as an uninterrupted sweep's); a file of a different sweep is refused.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import ScenarioError
from dqlqr.studies.axes import Axis, SweepError, axes_from, format_value, used_by
from dqlqr.studies.results import ResultRows, SweepTable
from dqlqr.studies.study import Batch, RunResult, RunSpec, Study, run_batch

Array = NDArray[np.float64]

__all__ = [
    "Axis",
    "Batch",
    "RunResult",
    "RunSpec",
    "Study",
    "SweepError",
    "SweepTable",
    "build_study",
    "run_batch",
    "start_configurations",
    "sweep",
]


# ---------------------------------------------------------------------- the plan


def build_study(
    scenario: str | os.PathLike[str] = "paper",
    axes: Sequence[Axis] = (),
    *,
    starts: int = 0,
    spread: float = 0.1,
    seed: int = 0,
) -> Study:
    """Check a sweep and build each grid point's scenario and starts (no run yet).

    Raises
    ------
    SweepError, ScenarioError
        A bad value (named ``key = value``), range, count or spread, before any run.
    """
    from dqlqr.scenario import load_scenario, scenario_data, scenario_from_data

    if not (isinstance(starts, int) and not isinstance(starts, bool) and starts >= 0):
        raise SweepError(f"starts: expected a whole number >= 0, got {starts!r}")
    if starts and not (isinstance(spread, int | float) and math.isfinite(spread) and spread > 0):
        raise SweepError(f"spread: expected an angle > 0 (rad), got {spread!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise SweepError(f"seed: expected a whole number >= 0, got {seed!r}")
    base = load_scenario(scenario)
    data, folder, label = scenario_data(scenario)
    study = Study(label, list(axes), starts, float(spread), seed, base)
    robots: dict[str, Any] = {}
    seen: set[str] = set()
    for combo in itertools.product(*(a.values for a in axes)):
        values = dict(zip((a.key for a in axes), combo, strict=True))
        kind = values.get("controller.kind", base.controller_kind)
        values = {k: (v if used_by(k, kind) else None) for k, v in values.items()}
        ident = json.dumps([format_value(v) for v in values.values()])
        if ident in seen:
            continue
        seen.add(ident)
        point_data = copy.deepcopy(data)
        for key, value in values.items():
            if value is not None:
                table, _, name = key.partition(".")
                point_data.setdefault(table, {})[name] = value
        robot_key = json.dumps(
            {k: v for k, v in point_data.get("robot", {}).items() if k != "q0"},
            sort_keys=True,
            default=str,
        )
        try:
            scn = scenario_from_data(
                point_data,
                folder=folder,
                label=label,
                path=base.path,
                robot=robots.get(robot_key),
            )
        except ScenarioError as exc:
            given = ", ".join(
                f"{k} = {format_value(v)}" for k, v in values.items() if v is not None
            )
            given = given or "the scenario"
            raise SweepError(f"{given}: {exc}") from None
        robots.setdefault(robot_key, scn.robot)
        study.points.append(values)
        study.scenarios.append(scn)
        study.start_q.append(start_configurations(scn, starts, spread, seed))
    return study


def start_configurations(scn: Any, starts: int, spread: float, seed: int) -> Array:
    """``(starts + 1, nq)``: ``q0``, then the random starts of the module docstring."""
    q0 = np.asarray(scn.q0, dtype=np.float64)
    if starts == 0:
        return q0[None, :].copy()
    robot = scn.robot
    if robot.nq != robot.nv:
        raise SweepError(
            f"starts: robot {robot.name!r} has nq = {robot.nq} != nv = {robot.nv} "
            "(continuous joints); random starts need one coordinate per joint"
        )
    lower, upper = robot.lower_limits, robot.upper_limits
    if scn.limits is not None and scn.limits.lower is not None:
        lower = np.maximum(lower, scn.limits.lower)
    if scn.limits is not None and scn.limits.upper is not None:
        upper = np.minimum(upper, scn.limits.upper)
    lo, hi = np.maximum(q0 - spread, lower), np.minimum(q0 + spread, upper)
    u = np.random.default_rng(seed).random((starts, q0.size))
    return np.vstack([q0, lo + u * (hi - lo)])


# ----------------------------------------------------------------------- the sweep


def sweep(
    scenario: str | os.PathLike[str] = "paper",
    over: Mapping[str, Any] | Sequence[str] | None = None,
    *,
    starts: int = 0,
    spread: float = 0.1,
    seed: int = 0,
    out: str | os.PathLike[str] | None = None,
    batch_size: int = 64,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
    client: Any = None,
) -> SweepTable:
    """Run a sweep (module docstring) and return its table.

    Parameters
    ----------
    scenario
        A scenario file or built-in name.
    over
        ``{"weights.r": "log:1e-4:1:50", "controller.kind": ["lqr", "k"], ...}`` (a spec
        string as on the command line, or the values), or ``["weights.r=...", ...]``.
    starts, spread, seed
        Random starts per grid point around ``q0``, within ``+-spread`` rad.
    out
        The results CSV; resumed when it holds this sweep's rows (``overwrite`` starts again).
    batch_size
        Runs per batch (one :func:`dqlqr.simulate_many` call); the results do not depend on it.
    progress
        ``progress(done, total)`` in runs, after each batch.
    workers, client
        ``1`` runs in this process; more runs the batches on a local Dask cluster of that
        many processes; a ``distributed.Client`` sends them to its cluster.

    Examples
    --------
    >>> table = dqlqr.sweep("paper", over={"weights.r": "log:1e-3:1e-1:5"})  # doctest: +SKIP
    >>> pandas.DataFrame(table)  # doctest: +SKIP
    """
    if not (isinstance(batch_size, int) and batch_size >= 1):
        raise SweepError(f"batch_size: expected a whole number >= 1, got {batch_size!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise SweepError(f"workers: expected a whole number >= 1, got {workers!r}")
    begin = time.perf_counter()
    study = build_study(scenario, axes_from(over), starts=starts, spread=spread, seed=seed)
    rows = ResultRows(study, out, batch_size)
    rows.open(overwrite)
    batches = study.batches(batch_size, skip=rows.rows)
    if progress is not None:
        progress(len(rows.rows), study.n_runs)

    def done(results: list[RunResult]) -> None:
        rows.add(results)
        rows.write()
        if progress is not None:
            progress(len(rows.rows), study.n_runs)

    if client is None and workers == 1:
        for batch in batches:
            done(run_batch(batch))
    else:
        from dqlqr.studies.cluster import run_on_dask

        run_on_dask(batches, done, workers=workers, client=client)
    rows.write()
    return rows.table(time.perf_counter() - begin)
