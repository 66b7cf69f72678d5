"""``dqlqr simulate``: one closed-loop run of a scenario, its metrics and its files."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from dqlqr_cli.common import Progress, emit_json, guarded, refuse_typed, warn
from dqlqr_cli.loading import (
    gain_text,
    load_schedule,
    plan_with_progress,
    receding_text,
    run_label,
    scenario_with_overrides,
    warn_meshes,
)
from dqlqr_cli.options import (
    CONTROL,
    PLANT,
    VIEWER_ONLY,
    HostOpt,
    JsonOpt,
    QuietOpt,
    ScenarioArg,
    scenario_options,
    warn_host,
)
from dqlqr_cli.outputs import Outputs

if TYPE_CHECKING:
    from dqlqr.loop import Trace
    from dqlqr.planner import Schedule
    from dqlqr.scenario import Scenario


@scenario_options(*CONTROL, "robot", *PLANT)
def simulate(
    ctx: typer.Context,
    scenario: ScenarioArg = "paper",
    schedule_path: Annotated[
        Path | None,
        typer.Option(
            "--schedule", help="Play this schedule (from `dqlqr plan`) instead of planning."
        ),
    ] = None,
    json_out: JsonOpt = False,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write the trace as .npz (for `dqlqr view`).")
    ] = None,
    csv: Annotated[
        Path | None, typer.Option("--csv", help="Write the trace as CSV, one row per step.")
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Write the paper's Fig. 1/2 panels for this run (.png)."),
    ] = None,
    html: Annotated[
        Path | None,
        typer.Option("--html", help="Write one offline HTML file that plays the run."),
    ] = None,
    view: Annotated[
        bool,
        typer.Option("--view", help="Play the run in meshcat in the browser until Ctrl-C."),
    ] = False,
    hulls: Annotated[
        bool,
        typer.Option(
            "--hulls",
            help="With --html or --view: also draw the arm's collision model as [collisions] "
            "sees it (its collision meshes as convex hulls).",
        ),
    ] = False,
    host: HostOpt = "127.0.0.1",
    quiet: QuietOpt = False,
    *,
    overrides: dict[str, Any],
) -> None:
    """Simulate the closed loop of a scenario and print its Table I metrics.

    Without a SCENARIO this is the paper's DQ-LQR run with r = 0.001: the COMAU Smart Six
    from theta0 on the paper's reference, 3 s at 1 ms.

    \b
    Examples:
      dqlqr simulate
      dqlqr simulate paper --schedule schedule.npz --json
      dqlqr simulate scenario.toml --controller kff --out trace.npz --plot fig.png
      dqlqr simulate ur5.toml --plant dynamic --latency 2 --json
      dqlqr simulate ur5.toml --plant mujoco --json
      dqlqr simulate paper --robot panda
    """
    with guarded():
        if not view:
            refuse_typed(ctx, ("host",), VIEWER_ONLY)
            if html is None:
                refuse_typed(ctx, ("hulls",), "drawn in playback; it goes with --html or --view")
        scn = scenario_with_overrides(scenario, overrides)
        from dqlqr.feasibility import run_warnings, scenario_warnings

        before = scenario_warnings(scn)  # said on loading (scenario_with_overrides)
        outputs = Outputs({**scn.files(), "the --schedule": schedule_path})
        outputs.add("--out", out)
        outputs.add("--csv", csv)
        outputs.add("--plot", plot)
        outputs.add("--html", html)
        schedule = None
        if schedule_path is not None:
            schedule = load_schedule(schedule_path, scn, overrides.get("solver"))
        scn.check_memory()
        with Progress(quiet) as bar:
            if scn.controller_kind == "lqr" and schedule is None and scn.window is None:
                schedule = plan_with_progress(scn, bar)
            ctrl = scn.controller(schedule)
            trace = scn.simulate(ctrl, progress=bar.bind("simulate"))
        _write_trace(outputs, scn, trace, hulls)
        result = _result(scn, trace, schedule_path, schedule, outputs)
        after = run_warnings(trace, scn.robot, sigma_threshold=scn.threshold)
        for w in after:
            warn(w["message"])
        result["warnings"] = before + after
        if json_out:
            emit_json(result)
        else:
            _print_result(result)
        if view:
            from dqlqr.viz import playback

            warn_host(host)
            warn_meshes(scn.robot)
            playback.serve(
                scn.robot, trace, out=sys.stderr if json_out else None, host=host, hulls=hulls
            )


def _write_trace(outputs: Outputs, scn: Scenario, trace: Trace, hulls: bool = False) -> None:
    if not outputs:
        return
    with outputs.writing() as staged:
        if "--out" in outputs:
            trace.save(staged("--out"))
        if "--csv" in outputs:
            trace.save_csv(staged("--csv"), scn.robot)
        if "--plot" in outputs:
            from dqlqr.viz import figures

            figures.plot_trace({run_label(scn): trace}, staged("--plot"))
        if "--html" in outputs:
            from dqlqr.viz import playback

            warn_meshes(scn.robot)
            playback.write_html(staged("--html"), scn.robot, trace, hulls=hulls)


def _family(scn: Scenario) -> dict[str, Any]:
    """The LQR family's member of an lqr run: ``rate_weight`` (W's spec) and ``feedforward``,
    only when set (the paper's LQR: nothing, the output as before)."""
    w = scn.weights
    if scn.controller_kind != "lqr" or (w.rate is None and not w.feedforward):
        return {}
    return {"rate_weight": None if w.rate is None else w.rate.describe(),
            "feedforward": w.feedforward}  # fmt: skip


def _result(
    scn: Scenario,
    trace: Trace,
    schedule_path: Path | None,
    schedule: Schedule | None,
    outputs: Outputs,
) -> dict[str, Any]:
    m = dict(trace.meta["metrics"])
    return {
        "scenario": scn.name,
        "controller": scn.controller_kind,
        "gain": scn.gain(),
        **_family(scn),
        # the solver that made the schedule played (not the command line's), else the one
        # that plans the receding horizon's windows; K and K+FF plan nothing
        "solver": schedule.meta.get("solver")
        if schedule is not None
        else (scn.solver if scn.controller_kind == "lqr" else None),
        "receding": scn.receding(),
        "robot": scn.robot.name,
        "metrics": m,
        "cost": trace.meta["cost"],
        "final_error": m["final_error"],
        "steps": int(trace.t.size - 1),
        "horizon": scn.horizon,
        "step": scn.step,
        "schedule": str(schedule_path) if schedule_path is not None else None,
        "limits": trace.meta["limits"],
        "constraints": trace.meta.get("constraints"),
        # [collisions]: the self-collision pairs' summary (dqlqr.constraints.collision)
        **_collisions(trace),
        "posture": scn.posture.describe() if scn.posture is not None else None,
        "plant": trace.meta.get("plant", {"kind": "kinematic"}),
        **contacts_report(trace),
        "outputs": {option.lstrip("-"): str(path) for option, path in outputs.items()},
    }


def _collisions(trace: Trace) -> dict[str, Any]:
    """``{"collisions": {pairs, active_steps, min_distance, closest_pair, closest_step}}`` of
    a run with ``[collisions]``."""
    report = (trace.meta.get("constraints") or {}).get("collisions")
    return {} if report is None else {"collisions": report}


def contacts_report(trace: Trace) -> dict[str, Any]:
    """``{"contacts": {count, first_time, max_penetration}}`` of a run on the mujoco plant."""
    from dqlqr.metrics import contact_summary

    summary = contact_summary(trace.t, trace.records)
    return {} if summary is None else {"contacts": summary}


_METRIC_NOTES = {
    "error": 'integral of ||e|| dt (Table I "Err.")',
    "velocity": 'integral of ||u|| dt (Table I "Vel.")',
    "speed_variation": 'tau sum | ||u_k|| - ||u_(k-1)|| | (Table I "Acc.")',
    "command_variation": "sum ||u_k - u_(k-1)||, u_(-1) = 0: integral of ||du/dt|| dt",
    "peak_command_rate": "max ||u_k - u_(k-1)|| / tau (1/s), the jump from rest included",
    "final_error": "||e(t_f)||",
    "peak_joint_speed": "max |qdot_i| (rad/s)",
    "min_sigma": "smallest singular value of N seen",
    "error_after_1_5s": "max ||e(t)|| for t >= 1.5 s",
    "torque": "integral of ||tau|| dt (N m s)",
    "peak_torque_ratio": "max |tau_i| / effort_i",
    "saturated_fraction": "fraction of control periods a torque limit clipped",
    "torque_variation": "integral of ||d tau/dt|| dt (N m)",
    "joint_acceleration": "integral of ||qddot|| dt (rad/s)",
    "peak_joint_acceleration": "max |qddot_i| (rad/s^2)",
}


_COST_NOTE = "J = tau sum (e'Qe + u'Ru) + e_N'Se_N, u = -N qdot (dqlqr optimality)"


def _print_result(result: dict[str, Any]) -> None:
    ctrl = result["controller"]
    gain = result["gain"]
    what = f"r = {gain_text(gain)}, solver {result['solver']}" if ctrl == "lqr" else f"k = {gain:g}"
    if result["receding"] is not None:
        what += ", " + receding_text(result["receding"])
    typer.echo(
        f"{result['scenario']}: {result['robot']}, {ctrl} ({what}), "
        f"{result['steps']} steps of {result['step']:g} s"
    )
    if result["plant"].get("kind") != "kinematic":  # the paper's plant goes without saying
        typer.echo(f"  {_plant_text(result['plant'])}")
    if result["posture"] is not None:
        typer.echo(f"  posture: gain {result['posture']['gain']:g} 1/s towards q_home")
    for key, value in result["metrics"].items():
        typer.echo(f"  {key:18s} {value:12.6f}  {_METRIC_NOTES.get(key, '')}".rstrip())
    typer.echo(f"  {'cost':18s} {result['cost']:12.6g}  {_COST_NOTE}")
    typer.echo(f"  {_limits_text(result['limits'], result['steps'])}")
    if result["constraints"] is not None:
        typer.echo(f"  {constraints_text(result['constraints'], result['steps'])}")
    if "collisions" in result:
        c = result["collisions"]
        typer.echo(
            f"  self-collision: {c['pairs']} pairs, rows active on {c['active_steps']} steps, "
            f"closest {c['min_distance']:.4g} m ({c['closest_pair']})"
            if c["pairs"]
            else "  self-collision: no pairs"
        )
    if "contacts" in result:
        # counted over the trace's samples, t_0 to t_K (the final state's too)
        typer.echo(f"  {contacts_text(result['contacts'], result['steps'] + 1, 'samples')}")
    for option, path in result["outputs"].items():
        typer.echo(f"wrote {path} (--{option})")


def contacts_text(contacts: dict[str, Any], n: int, unit: str) -> str:
    """The text line of a mujoco run's contacts over its ``n`` samples (or cycles: ``unit``)."""
    c = contacts
    if not c["count"]:
        return f"contacts: none at {n} {unit}"
    return (
        f"contacts: at {c['count']} of {n} {unit}, the first at t = {c['first_time']:g} s, "
        f"at most {c['max_penetration'] * 1e3:.3g} mm deep"
    )


def constraints_text(report: dict[str, Any], steps: int) -> str:
    obstacles = "; ".join(
        f"{o['name']!r} at {o['min_distance']:.4g} m at the closest (margin {o['margin']:g})"
        for o in report["obstacles"]
    )
    text = (
        f"constraints ({report['method']}, {report['solver']}): active on "
        f"{report['active_steps']} of {steps} steps, infeasible on {report['infeasible_steps']}"
    )
    return f"{text}; {obstacles}" if obstacles else text


def _plant_text(plant: dict[str, Any]) -> str:
    """The plant the run drove, with every setting (a plant other than the kinematic one)."""
    units = {"step": " s", "bandwidth": " rad/s", "latency": " periods", "noise": " rad"}
    shown = []
    for key, value in plant.items():
        if key in ("kind", "effort") or isinstance(value, list | dict):
            continue
        if isinstance(value, bool):
            value = "on" if value else "off"
        shown.append(f"{key.replace('_', ' ')} {value}{units.get(key, '')}")
    return f"plant: {plant.get('kind')} ({', '.join(shown)})"


def _limits_text(limits: dict[str, Any], steps: int) -> str:
    if limits["enforced"] and limits.get("method") == "qp":
        return (
            f"joint limits (qp): a velocity row active on {limits['velocity_limited_steps']} of "
            f"{steps} steps, a position row on {limits['position_limited_steps']} of {steps}, an "
            f"acceleration row on {limits['acceleration_limited_steps']} of {steps}"
        )
    if limits["enforced"]:
        return (
            f"joint limits: velocity scaled on {limits['velocity_limited_steps']} of {steps} "
            f"steps, a joint stopped at a position limit on {limits['position_limited_steps']} "
            f"of {steps} steps"
        )
    over = limits["steps_over_urdf_velocity_limits"]
    return f"joint limits: not enforced (--limits); above the URDF's speeds on {over} steps"
