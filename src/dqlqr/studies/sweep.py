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
bits), and the batches are cut from the sweep's definition and the batch size alone, so the
file is the same bit for bit wherever and in whatever order the batches ran (one process, a
local cluster, a scheduler, interrupted and resumed). Another batch size changes the
metrics in their last bits only (within 1e-12: the batched loop's products round
differently for other batch mates). The file is rewritten, atomically, after each completed
batch; beside it ``<file>.sweep.json`` records which sweep it holds (and the batch size).
Running the same sweep again with the same output resumes it (only the missing runs run, and
the file ends as an uninterrupted sweep's); a file of a different sweep is refused.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import time
import tomllib
from collections.abc import Callable, Container, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqlqr.errors import DqlqrError, InputError, RunError, ScenarioError

Array = NDArray[np.float64]

#: Results-file format (recorded in the ``.sweep.json`` beside it).
SWEEP_FORMAT = 1
#: Keys used only by some controller kinds (a prefix ending in "." covers a whole table).
CONTROLLER_KEYS: dict[str, frozenset[str]] = {
    "weights.": frozenset({"lqr"}),
    "controller.solver": frozenset({"lqr"}),
    "disturbance.modelled": frozenset({"lqr"}),
    "controller.k": frozenset({"k", "kff"}),
    "controller.feedforward": frozenset({"kff"}),
}
#: The per-run fields of a :class:`~dqlqr.scenario.Scenario` (the rest is the group's).
RUN_FIELDS = (
    "weights",
    "controller_kind",
    "k",
    "solver",
    "feedforward",
    "threshold",
    "damping",
    "disturbance_modelled",
)
_GROUP_SKIP = {"name", "path", "q0", "weights", "controller", "k", "solver"} | {
    "threshold",
    "damping",
    "disturbance_modelled",
}


class SweepError(InputError):
    """A sweep definition or a results file that cannot be used (bad axis, different sweep)."""


# ------------------------------------------------------------------------------ axes


@dataclass(frozen=True)
class Axis:
    """One swept key: ``key`` in dotted form (``"weights.r"``) and its values (TOML types)."""

    key: str
    values: tuple[Any, ...]


def parse_values(key: str, spec: str) -> tuple[Any, ...]:
    """The values of ``--over KEY=SPEC``.

    ``log:a:b:n`` is ``n`` numbers from ``a`` to ``b`` (both included, geometric), ``lin:a:b:n``
    the same evenly spaced; ``[...]`` is a TOML array (for vector values: ``robot.q0=[[...],
    [...]]``); anything else a comma list whose items are TOML values (``0.1``, ``true``) or,
    failing that, strings (``lqr``).
    """
    text = spec.strip()
    if text.startswith(("log:", "lin:")):
        return _range(key, text)
    if text.startswith("["):
        try:
            values = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise SweepError(f"{key}: {text!r} is not a TOML array ({exc})") from None
        if not values:
            raise SweepError(f"{key}: expected at least one value, got an empty array")
        return tuple(values)
    items = [item.strip() for item in text.split(",")]
    if not text or any(not item for item in items):
        raise SweepError(
            f"{key}: expected a comma list of values (0.1,0.05), log:a:b:n or lin:a:b:n, "
            f"got {spec!r}"
        )
    return tuple(_scalar(item) for item in items)


def _scalar(item: str) -> Any:
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item


def _range(key: str, text: str) -> tuple[float, ...]:
    kind, *parts = text.split(":")
    form = f"{kind}:start:stop:count (count >= 1{', start and stop > 0' if kind == 'log' else ''})"
    try:
        if len(parts) != 3:
            raise ValueError
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise SweepError(f"{key}: expected {form}, got {text!r}") from None
    if n < 1 or not (math.isfinite(a) and math.isfinite(b)) or (kind == "log" and min(a, b) <= 0):
        raise SweepError(f"{key}: expected {form}, got {text!r}")
    if n == 1:
        if a != b:
            raise SweepError(f"{key}: {text!r} has one value but start != stop")
        return (a,)
    values = np.geomspace(a, b, n) if kind == "log" else np.linspace(a, b, n)
    return tuple(float(v) for v in values)


def parse_over(option: str) -> Axis:
    """``"KEY=VALUES"`` (the command line's ``--over``) as an :class:`Axis`."""
    key, sep, spec = option.partition("=")
    if not sep:
        raise SweepError(
            f"--over {option!r}: expected KEY=VALUES, e.g. weights.r=log:1e-4:1:50 or "
            "controller.kind=lqr,k,kff"
        )
    key = key.strip()
    check_key(key)
    return Axis(key, parse_values(key, spec))


def check_key(key: str) -> None:
    """Raise :class:`SweepError` unless ``key`` is ``table.key`` of a scenario file."""
    import difflib

    from dqlqr.scenario import SCHEMA

    valid = [f"{t}.{k}" for t, keys in SCHEMA.items() for k in keys]
    if key not in valid:
        close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]}?" if close else ""
        raise SweepError(
            f"{key}: unknown scenario key; expected table.key, one of {', '.join(valid)}{hint}"
        )


def axes_from(over: Mapping[str, Any] | Sequence[str] | None) -> list[Axis]:
    """Axes from the API's ``{key: values}`` (values a spec string or a sequence) or a list
    of ``"KEY=VALUES"`` strings."""
    if over is None:
        return []
    axes: list[Axis] = []
    if isinstance(over, Mapping):
        for key, values in over.items():
            check_key(key)
            if isinstance(values, str):
                axes.append(Axis(key, parse_values(key, values)))
            else:
                vals = tuple(_plain(v) for v in values)
                if not vals:
                    raise SweepError(f"{key}: expected at least one value")
                axes.append(Axis(key, vals))
    else:
        axes = [parse_over(o) for o in over]
    seen = set()
    for axis in axes:
        if axis.key in seen:
            raise SweepError(f"{axis.key}: swept twice; give all its values in one --over")
        seen.add(axis.key)
    return axes


def _plain(v: Any) -> Any:
    """A value as TOML would hold it (numpy scalars and arrays to floats and lists)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def used_by(key: str, kind: str) -> bool:
    """Whether the controller ``kind`` uses the scenario key ``key`` (module docstring)."""
    for prefix, kinds in CONTROLLER_KEYS.items():
        if (key.startswith(prefix) if prefix.endswith(".") else key == prefix) and kind in (
            "lqr",
            "k",
            "kff",
        ):
            return kind in kinds
    return True


def format_value(value: Any) -> str:
    """A CSV cell: ``""`` for None, ``repr`` for floats, TOML spelling otherwise."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int | str):
        return str(value)
    return json.dumps(value, separators=(",", ":"))


# ---------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class RunSpec:
    """One run of a batch: its index, start configuration and per-run scenario fields."""

    run: int
    q0: Array
    settings: dict[str, Any]


@dataclass(frozen=True)
class Batch:
    """Runs of one group: ``scenario`` gives the robot, grid, reference, disturbance, limits
    and posture; each run replaces :data:`RUN_FIELDS` and ``q0``."""

    scenario: Any
    runs: tuple[RunSpec, ...]


@dataclass(frozen=True)
class RunResult:
    """A run's metrics (empty when it failed) and its status (``"ok"`` or the reason)."""

    run: int
    metrics: dict[str, float]
    status: str


@dataclass
class Study:
    """A checked sweep definition: every grid point's scenario, its runs and their cells."""

    name: str
    axes: list[Axis]
    starts: int
    spread: float
    seed: int
    base: Any
    points: list[dict[str, Any]] = field(default_factory=list)
    scenarios: list[Any] = field(default_factory=list)
    start_q: list[Array] = field(default_factory=list)

    @property
    def n_runs(self) -> int:
        """``points * (starts + 1)``."""
        return len(self.points) * (self.starts + 1)

    def key_cells(self, run: int) -> list[str]:
        """The swept keys' cells of ``run`` and its start index, as the CSV writes them."""
        point, start = divmod(run, self.starts + 1)
        values = self.points[point]
        return [format_value(values[a.key]) for a in self.axes] + [str(start)]

    def identity(self) -> dict[str, Any]:
        """What makes a sweep this sweep (stored beside the results file)."""
        from dqlqr import __version__

        return {
            "format": SWEEP_FORMAT,
            "dqlqr": __version__,
            "scenario": self.base.describe(),
            "over": [[a.key, [format_value(v) for v in a.values]] for a in self.axes],
            "starts": self.starts,
            "spread": self.spread,
            "seed": self.seed,
            "runs": self.n_runs,
        }

    def digest(self) -> str:
        """A hash of :meth:`identity`."""
        text = json.dumps(self.identity(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def batches(self, batch_size: int, skip: Container[int] = ()) -> list[Batch]:
        """The sweep's batches: its runs grouped by robot and grid, cut in run order within a
        group into batches of ``batch_size``; those whose runs are all in ``skip`` left out.

        The cut depends on the sweep and ``batch_size`` only (not on what ``skip`` holds), so
        a run always shares its batch with the same runs: the batched loop's last bits
        depend on a run's batch mates.
        """
        groups: dict[str, list[int]] = {}
        keys = [_group_key(s) for s in self.scenarios]
        for run in range(self.n_runs):
            groups.setdefault(keys[run // (self.starts + 1)], []).append(run)
        out = []
        for members in groups.values():
            for i in range(0, len(members), batch_size):
                chunk = members[i : i + batch_size]
                if all(r in skip for r in chunk):
                    continue
                first = self.scenarios[chunk[0] // (self.starts + 1)]
                out.append(Batch(first, tuple(self._run_spec(r) for r in chunk)))
        return out

    def _run_spec(self, run: int) -> RunSpec:
        point, start = divmod(run, self.starts + 1)
        scn = self.scenarios[point]
        settings = {name: getattr(scn, name) for name in RUN_FIELDS}
        return RunSpec(run, self.start_q[point][start], settings)


def _group_key(scn: Any) -> str:
    desc = {k: v for k, v in scn.describe().items() if k not in _GROUP_SKIP}
    return json.dumps(desc, sort_keys=True, default=str) + f"#{id(scn.robot)}"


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


# --------------------------------------------------------------------- one batch


def run_batch(batch: Batch) -> list[RunResult]:
    """Plan and simulate the runs of one batch; failures become results with their reason.

    The LQR runs sharing a solver (and modelled disturbance) are planned by one
    :func:`dqlqr.plan_many`; every run goes through one :func:`dqlqr.simulate_many`. Should
    either refuse the batch as a whole, its runs are tried one by one, so each failure is
    the failing run's own.
    """
    # overflow is reported as failed runs, not as numpy warnings on the way
    with np.errstate(over="ignore", invalid="ignore"):
        return _run_batch(batch)


def _run_batch(batch: Batch) -> list[RunResult]:
    from dqlqr.control import LQRController
    from dqlqr.lqr import plan_many
    from dqlqr.scenario import check_finite_metrics

    base = batch.scenario
    scns = [dataclasses.replace(base, **r.settings) for r in batch.runs]
    status: dict[int, str] = {}
    controllers: dict[int, Any] = {}
    plans: dict[str, list[int]] = {}
    for i, s in enumerate(scns):
        if s.controller_kind == "lqr":
            dist = s.modelled_disturbance
            key = json.dumps([s.solver, None if dist is None else dist.describe()])
            plans.setdefault(key, []).append(i)
        else:
            try:
                controllers[i] = s.controller()
            except DqlqrError as exc:
                status[i] = one_line(str(exc))
    for idx in plans.values():
        s0 = scns[idx[0]]
        schedules: list[Any]
        try:
            schedules = plan_many(
                base.trajectory,
                [scns[i].weights for i in idx],
                base.horizon,
                base.step,
                s0.solver,
                s0.modelled_disturbance,
            )
        except DqlqrError:
            schedules = []
            for i in idx:
                try:
                    schedules.append(scns[i].plan())
                except DqlqrError as exc:
                    schedules.append(None)
                    status[i] = one_line(str(exc))
        for i, schedule in zip(idx, schedules, strict=True):
            if schedule is not None:
                controllers[i] = LQRController(schedule, pinv=scns[i].pseudoinverse())
    live = sorted(controllers)
    traces = dict(zip(live, _simulate(base, batch, live, controllers), strict=True))
    out = []
    for i, spec in enumerate(batch.runs):
        trace = traces.get(i)
        if isinstance(trace, DqlqrError):
            status[i] = one_line(str(trace))
        elif trace is not None:
            try:
                check_finite_metrics(trace)
            except RunError as exc:
                status[i] = one_line(str(exc))
        if i in status or trace is None:
            out.append(RunResult(spec.run, {}, status[i]))
        else:
            out.append(RunResult(spec.run, dict(trace.meta["metrics"]), "ok"))
    return out


def _simulate(base: Any, batch: Batch, live: list[int], controllers: dict[int, Any]) -> list[Any]:
    from dqlqr.simulate import simulate_many

    def many(idx: list[int]) -> list[Any]:
        return simulate_many(
            base.robot,
            np.array([batch.runs[i].q0 for i in idx]),
            base.trajectory,
            [controllers[i] for i in idx],
            base.horizon,
            base.step,
            disturbance=base.disturbance,
            limits=base.limits,
            posture=base.posture,
            errors="return",
        )

    if not live:
        return []
    try:
        return many(live)
    except DqlqrError:
        out: list[Any] = []
        for i in live:
            try:
                out.extend(many([i]))
            except DqlqrError as exc:
                out.append(exc)
        return out


def one_line(text: str) -> str:
    """``text`` on one line (a status cell)."""
    return " ".join(text.split())


# -------------------------------------------------------------------- the results


class SweepTable(dict[str, np.ndarray]):
    """A sweep's results as columns: ``{name: numpy array}``, one entry per run.

    A plain ``dict`` subclass, so ``pandas.DataFrame(table)`` is a DataFrame and
    ``table["error"]`` a float array. Columns: ``run``, ``start`` (int), each swept key (float
    where every value is a number, NaN where empty; else objects, None where empty), each
    metric (float, NaN for a failed run) and ``status`` (str).

    Attributes
    ----------
    swept
        The swept keys, in the order given.
    metric_names
        The metric columns.
    meta
        ``scenario`` (its name), ``controller`` (the scenario's own kind), ``r`` and ``k``
        (its own gains), ``starts``, ``seconds``.
    """

    def __init__(
        self,
        columns: Mapping[str, np.ndarray],
        swept: Sequence[str],
        metric_names: Sequence[str],
        meta: Mapping[str, Any],
    ) -> None:
        super().__init__(columns)
        self.swept = tuple(swept)
        self.metric_names = tuple(metric_names)
        self.meta = dict(meta)

    @property
    def n_runs(self) -> int:
        """The number of rows."""
        return int(self["run"].size)

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Which runs completed."""
        return np.asarray(self["status"] == "ok", dtype=bool)

    def controller_kinds(self) -> NDArray[Any]:
        """Each run's controller kind (the swept ``controller.kind``, else the scenario's)."""
        if "controller.kind" in self:
            return np.asarray(self["controller.kind"], dtype=object)
        return np.full(self.n_runs, self.meta.get("controller", "lqr"), dtype=object)

    def gains(self) -> Array:
        """Each run's gain: ``r`` for LQR (NaN if not a number), ``k`` for K and K+FF."""
        kinds = self.controller_kinds()
        out = np.full(self.n_runs, np.nan)
        for kind, key, default in (
            ("lqr", "weights.r", self.meta.get("r")),
            ("k", "controller.k", self.meta.get("k")),
            ("kff", "controller.k", self.meta.get("k")),
        ):
            sel = kinds == kind
            if key in self and self[key].dtype.kind == "f":
                out[sel] = self[key][sel]
            elif isinstance(default, int | float):
                out[sel] = float(default)
        return out

    def frontier(self) -> list[dict[str, Any]]:
        """The grid points no other beats on both error and velocity (medians over starts),
        by increasing velocity: ``{"controller", "gain", <swept keys>, "error", "velocity",
        "runs"}``."""
        return [p.as_dict(self.swept) for p in frontier_points(self) if p.nondominated]


@dataclass
class FrontierPoint:
    """A grid point on the error-versus-effort plane (medians and 10-90 % over starts)."""

    kind: str
    gain: float
    values: dict[str, Any]
    runs: list[int]
    error: float
    velocity: float
    error_band: tuple[float, float]
    velocity_band: tuple[float, float]
    nondominated: bool = False

    def family(self, swept: Sequence[str]) -> tuple[str, tuple[tuple[str, str], ...]]:
        """The curve it belongs to: its controller kind and the other swept keys' values."""
        gain_key = "weights.r" if self.kind == "lqr" else "controller.k"
        others = tuple(
            (k, format_value(self.values[k]))
            for k in swept
            if k not in ("controller.kind", gain_key) and self.values.get(k) is not None
        )
        return self.kind, others

    def as_dict(self, swept: Sequence[str]) -> dict[str, Any]:
        """JSON-able: controller, gain, swept values, error, velocity, runs."""
        return {
            "controller": self.kind,
            "gain": None if math.isnan(self.gain) else self.gain,
            **{k: self.values.get(k) for k in swept},
            "error": self.error,
            "velocity": self.velocity,
            "runs": self.runs,
        }


def frontier_points(table: SweepTable) -> list[FrontierPoint]:
    """The table's grid points with completed runs, by increasing velocity; the
    non-dominated ones (none has both less error and less velocity, one strictly) marked."""
    kinds, gains, ok = table.controller_kinds(), table.gains(), table.ok
    points: dict[tuple[Any, ...], list[int]] = {}
    for i in range(table.n_runs):
        if ok[i]:
            key = tuple(format_value(_cell(table[k][i])) for k in table.swept)
            points.setdefault(key, []).append(i)
    out = []
    for rows in points.values():
        err, vel = table["error"][rows], table["velocity"][rows]
        i0 = rows[0]
        out.append(
            FrontierPoint(
                kind=str(kinds[i0]),
                gain=float(gains[i0]),
                values={k: _cell(table[k][i0]) for k in table.swept},
                runs=[int(table["run"][i]) for i in rows],
                error=float(np.median(err)),
                velocity=float(np.median(vel)),
                error_band=(float(np.percentile(err, 10)), float(np.percentile(err, 90))),
                velocity_band=(float(np.percentile(vel, 10)), float(np.percentile(vel, 90))),
            )
        )
    out.sort(key=lambda p: (p.velocity, p.error))
    best = math.inf
    for p in out:  # by velocity: non-dominated iff its error beats every cheaper point's
        if p.error < best:
            p.nondominated = True
            best = p.error
    return out


def _cell(v: Any) -> Any:
    if isinstance(v, float | np.floating) and math.isnan(v):
        return None
    return _plain(v)


# --------------------------------------------------------------------- the file


class ResultRows:
    """A sweep's completed rows as CSV cells, and the file that keeps them."""

    def __init__(
        self, study: Study, path: str | os.PathLike[str] | None = None, batch_size: int = 64
    ) -> None:
        self.study = study
        self.batch_size = batch_size
        self.path = None if path is None else Path(path)
        self.rows: dict[int, tuple[dict[str, str], str]] = {}
        self._ident: dict[str, Any] | None = None

    @property
    def sidecar(self) -> Path:
        """``<file>.sweep.json``: which sweep the file holds."""
        assert self.path is not None
        return self.path.with_name(self.path.name + ".sweep.json")

    def open(self, overwrite: bool = False) -> None:
        """Check the output; resume from it when it holds rows of this same sweep.

        Raises
        ------
        SweepError
            If the file holds another sweep's results (or its rows do not match this sweep).
        """
        from dqlqr.files import check_output_path

        if self.path is None:
            return
        check_output_path(self.path, "results.csv")
        ident = {
            "sweep": self.study.digest(),
            "batch_size": self.batch_size,
            **self.study.identity(),
        }
        if self.path.exists() and not overwrite:
            try:
                recorded = json.loads(self.sidecar.read_text())
                digest, size = recorded["sweep"], recorded["batch_size"]
            except (OSError, ValueError, KeyError, TypeError):
                digest = size = None
            if digest != ident["sweep"]:
                why = "of a different sweep" if digest else f"without {self.sidecar.name}"
                raise SweepError(
                    f"{self.path}: exists, a results file {why}; remove it, choose another "
                    "output, or pass --overwrite (overwrite=True) to start again"
                )
            if size != self.batch_size:
                raise SweepError(
                    f"{self.path}: was written with batch size {size}, this is {self.batch_size}; "
                    f"resume with --batch-size {size} (batch_size={size}): a run's last bits "
                    "depend on the runs batched with it"
                )
            self._read()
        elif self.path.exists():
            self.path.unlink()
        self._ident = ident

    def _read(self) -> None:
        assert self.path is not None
        study = self.study
        try:
            with self.path.open(newline="", encoding="utf-8") as f:
                lines = list(csv.reader(f))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise SweepError(f"{self.path}: cannot read the results file ({exc})") from None
        head = ["run", *(a.key for a in study.axes), "start"]
        if not lines or lines[0][: len(head)] != head or lines[0][-1] != "status":
            raise SweepError(f"{self.path}: not this sweep's results (header {lines[:1]})")
        names = lines[0][len(head) : -1]
        for n, cells in enumerate(lines[1:], start=2):
            try:
                run = int(cells[0])
                ok = len(cells) == len(lines[0]) and 0 <= run < study.n_runs
                ok = ok and cells[1 : len(head)] == study.key_cells(run) and run not in self.rows
            except (ValueError, IndexError):
                ok = False
            if not ok:
                raise SweepError(f"{self.path}: line {n} is not a row of this sweep")
            metrics = {k: v for k, v in zip(names, cells[len(head) : -1], strict=True) if v}
            self.rows[run] = (metrics, cells[-1])

    def add(self, results: Iterable[RunResult]) -> None:
        """Record completed runs (metrics as ``repr`` of their floats)."""
        for r in results:
            self.rows[r.run] = ({k: repr(float(v)) for k, v in r.metrics.items()}, r.status)

    def metric_names(self) -> list[str]:
        """The metric columns: every metric of the rows, in order of first appearance."""
        names: dict[str, None] = {}
        for run in sorted(self.rows):
            names.update(dict.fromkeys(self.rows[run][0]))
        return list(names)

    def header(self) -> list[str]:
        """``run``, the swept keys, ``start``, the metrics, ``status``."""
        return ["run", *(a.key for a in self.study.axes), "start", *self.metric_names(), "status"]

    def lines(self) -> list[list[str]]:
        """Every completed row's cells, by run."""
        names = self.metric_names()
        return [
            [str(run), *self.study.key_cells(run)]
            + [self.rows[run][0].get(k, "") for k in names]
            + [self.rows[run][1]]
            for run in sorted(self.rows)
        ]

    def write(self) -> None:
        """Rewrite the file with every completed row, atomically."""
        from dqlqr.files import atomic_write_bytes

        if self.path is None:
            return
        if self._ident is not None:  # first: the file is never without its sweep's record
            atomic_write_bytes(self.sidecar, (json.dumps(self._ident, indent=2) + "\n").encode())
            self._ident = None
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.header())
        writer.writerows(self.lines())
        atomic_write_bytes(self.path, buf.getvalue().encode("utf-8"))

    def table(self, seconds: float = math.nan) -> SweepTable:
        """The rows as a :class:`SweepTable`."""
        study = self.study
        header, lines = self.header(), self.lines()
        cols = list(zip(*lines, strict=True)) if lines else [()] * len(header)
        columns: dict[str, np.ndarray] = {}
        keys = [a.key for a in study.axes]
        names = self.metric_names()
        for name, cells in zip(header, cols, strict=True):
            if name in ("run", "start"):
                columns[name] = np.array([int(c) for c in cells], dtype=np.int64)
            elif name in names:
                columns[name] = np.array([float(c) if c else np.nan for c in cells])
            elif name == "status":
                columns[name] = np.array(cells, dtype=object)
            else:
                columns[name] = _key_column(cells)
        base = study.base
        meta = {
            "scenario": study.name,
            "controller": base.controller_kind,
            "r": base.weights.r.describe(),
            "k": base.k,
            "starts": study.starts,
            "seconds": seconds,
        }
        return SweepTable(columns, keys, names, meta)


def _key_column(cells: Sequence[str]) -> np.ndarray:
    values = [_scalar(c) if c else None for c in cells]
    numbers = [v for v in values if v is not None]
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in numbers):
        return np.array([np.nan if v is None else float(v) for v in values])
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):  # one by one: lists stay lists, not a 2-D array
        out[i] = v
    return out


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

    Example
    -------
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
