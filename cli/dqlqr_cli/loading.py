"""What several commands load: the scenario with its overrides, a schedule, a trace."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from dqlqr_cli.common import Progress, fail, warn

if TYPE_CHECKING:
    from dqlqr.loop import Trace
    from dqlqr.planner import Schedule
    from dqlqr.scenario import Scenario


def scenario_with_overrides(
    name: str, options: dict[str, Any], *, plan_only: bool = False
) -> Scenario:
    """Load the scenario and apply the command line's overrides (errors name the option).

    ``options`` are a command's scenario options (:func:`dqlqr_cli.options.scenario_options`),
    by their parameter names: :func:`override_keywords` turns them into the keyword arguments of
    :meth:`~dqlqr.scenario.Scenario.with_overrides`. An option the scenario's controller would
    not read is refused (:func:`refuse_unread`), unless the command only plans (``plan_only``).
    """
    from dqlqr.errors import DqlqrError
    from dqlqr.scenario import load_scenario

    # the gains are checked against the step once the options apply (with_overrides)
    overridden = any(options.get(key) is not None for key in ("k", "step", "controller"))
    scn = load_scenario(name, run_horizon=options.get("horizon"), check_gains=not overridden)
    try:
        scn = scn.with_overrides(**override_keywords(options))
    except DqlqrError as exc:
        # an option's error names the option; the scenario's own (a gain its file sets that
        # no option changed) names the file
        raise fail(str(exc) if str(exc).startswith(f"{scn.name}: ") else f"--{exc}") from None
    if not plan_only:
        refuse_unread(scn, options)
    warn_scenario(scn)
    return scn


def refuse_unread(scn: Scenario, options: dict[str, Any]) -> None:
    """Refuse an option that the run of ``scn``'s controller does not read: ``--k`` for LQR
    (whose gain comes from ``--r``), ``--solver`` for K and K+FF (which plan nothing)."""
    kind = scn.controller_kind
    for key in ("rate_weight", "feedforward"):
        if options.get(key) is not None and kind != "lqr":
            name = key.replace("_", "-")
            raise fail(
                f"--{name}: a member of the LQR family (the lqr controller's plan); this run's "
                f"controller is {kind}"
            )
    if options.get("k") is not None and kind == "lqr":
        raise fail(
            f"--k {options['k']:g}: the gain of the k and kff controllers; this run's controller "
            "is lqr, whose gain comes from --r (or choose --controller k or kff)"
        )
    if options.get("solver") is not None and kind != "lqr":
        raise fail(
            f"--solver {options['solver']}: the Riccati solver of the lqr controller's plan; this "
            f"run's controller is {kind}, which plans nothing"
        )


def override_keywords(options: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :meth:`~dqlqr.scenario.Scenario.with_overrides` for a
    command's scenario options: each under its own name, but the ``[plant]`` keys (the
    options :data:`dqlqr.scenario.spec.PLANT_OPTIONS` names, ``--plant-step`` for ``step``,
    ...) gathered into ``plant_options``, as that method takes them."""
    from dqlqr.scenario.spec import PLANT_OPTIONS

    kwargs = dict(options)
    plant = {
        key: kwargs.pop(param)
        for key, option in PLANT_OPTIONS.items()
        if (param := option.replace("-", "_")) in kwargs
    }
    if plant:
        kwargs["plant_options"] = plant
    return kwargs


def warn_meshes(robot: Any) -> None:
    """Say on stderr that playback draws joint frames, and why, when the URDF's meshes were not
    found."""
    if robot is not None and robot.visual_model is None and robot.visual_error:
        warn(f"{robot.visual_error}; the arm is drawn as joint frames")


def warn_scenario(scn: Scenario) -> None:
    """Say on stderr what looks wrong in the scenario before any run (a reference file's
    units, rounded quaternions: :func:`dqlqr.feasibility.scenario_warnings`)."""
    from dqlqr.feasibility import scenario_warnings

    for w in scenario_warnings(scn):
        warn(w["message"])


def load_schedule(path: Path, scn: Scenario, solver: str | None = None) -> Schedule:
    """Read ``--schedule`` and check that it was planned for this scenario (and with the
    ``--solver`` typed, if one was: a schedule played is not planned again)."""
    from dqlqr.errors import ScheduleError
    from dqlqr.planner import Schedule

    if scn.controller_kind != "lqr":
        raise fail(
            f"--schedule {path}: only the lqr controller plays a schedule, this run's controller "
            f"is {scn.controller_kind!r}"
        )
    refuse_other_kind(path, "--schedule", "a schedule", "written by `dqlqr plan -o`")
    schedule = Schedule.load(path)
    try:
        scn.check_schedule(schedule, any_step=True)
    except ScheduleError as exc:
        raise fail(f"--schedule {path}: not planned for {scn.name}: {exc}") from None
    planned = schedule.meta.get("solver")
    if solver is not None and planned != scn.solver:
        raise fail(
            f"--solver {solver}: the --schedule {path} was planned with {planned}, and a schedule "
            "played is not planned again; leave --solver out, or plan with it (dqlqr plan)"
        )
    return schedule


def refuse_other_kind(path: Path, option: str, kind: str, made_by: str) -> None:
    """Refuse a file that is clearly another kind than ``kind`` (a trace for a schedule, ...).

    Damaged or unknown files go on to the reader, whose message says what is wrong inside.
    """
    from dqlqr.files import what_is

    if not path.is_file():
        return
    found = what_is(path)
    generic = ("a damaged zip", "an unreadable", "a binary file", "an empty file")
    if found.startswith(kind) or found.startswith(generic):
        return
    where = f"{option} {path}" if option else str(path)
    raise fail(f"{where}: is {found}, not {kind}; expected {kind} {made_by}")


def plan_with_progress(scn: Scenario, bar: Progress) -> Schedule:
    bar.update("plan", 0, 1)
    schedule = scn.plan()
    bar.update("plan", 1, 1)
    return schedule


def load_trace(path: Path) -> Trace:
    from dqlqr.loop import Trace

    refuse_other_kind(path, "", "a trace", "written by `dqlqr simulate --out`")
    return Trace.load(path)


def run_label(scn: Scenario) -> str:
    if scn.controller_kind == "lqr":
        w = scn.weights
        rate = "" if w.rate is None else f" W={gain_text(w.rate.describe())}"
        return f"LQR{'+FF' if w.feedforward else ''} r={gain_text(scn.gain())}{rate}"
    return f"{'K' if scn.controller_kind == 'k' else 'K+FF'} k={scn.k:g}"


def receding_text(receding: dict[str, float]) -> str:
    """A receding horizon (:meth:`~dqlqr.scenario.Scenario.receding`: its ``window`` and
    ``replan``, either left out when the caller shows it elsewhere) in words."""
    parts = [f"window {receding['window']:g} s"] if "window" in receding else []
    if "replan" in receding:
        parts.append(f"replanned every {receding['replan']:g} s")
    return "receding horizon: " + ", ".join(parts)


def gain_text(gain: Any) -> str:
    return f"{gain:g}" if isinstance(gain, int | float) else "(time-varying or matrix)"
