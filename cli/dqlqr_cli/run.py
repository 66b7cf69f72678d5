"""``dqlqr run``: the controller live on an arm's clock (the built-in simulated arm, or another)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from dqlqr_cli import ignore_ctrl_c_from_now
from dqlqr_cli.common import Progress, emit_json, fail, guarded, refuse_typed, warn
from dqlqr_cli.loading import plan_with_progress, scenario_with_overrides
from dqlqr_cli.options import (
    CONTROL,
    VIEWER_ONLY,
    HostOpt,
    JsonOpt,
    QuietOpt,
    ScenarioArg,
    any_case,
    scenario_options,
    warn_host,
)
from dqlqr_cli.outputs import Outputs
from dqlqr_cli.simulate import constraints_text, contacts_report, contacts_text


@scenario_options(*CONTROL)
def run(
    ctx: typer.Context,
    scenario: ScenarioArg = "paper",
    arm: Annotated[
        str,
        typer.Option(
            "--arm",
            callback=any_case("dqlqr.live.arm:ARMS"),
            help="The arm: sim (the scenario's plant on the wall clock), mujoco (the arm in "
            "MuJoCo stepped to the wall clock: pip install dqlqr[mujoco]) or ros2 (a ROS 2 robot "
            "over DDS, the scenario's [ros2] table: pip install dqlqr[ros2]).",
        ),
    ] = "sim",
    rate: Annotated[float, typer.Option("--rate", help="Control cycles per second (Hz).")] = 1000.0,
    duration: Annotated[
        float | None,
        typer.Option("--duration", help="Seconds to run (default and at most: the horizon)."),
    ] = None,
    max_missed: Annotated[
        int | None,
        typer.Option(
            "--max-missed",
            help="Stop safely after this many consecutive deadline misses (default: never).",
        ),
    ] = None,
    realtime: Annotated[
        bool,
        typer.Option(
            "--realtime", help="Ask for the real-time scheduler (SCHED_FIFO) where allowed."
        ),
    ] = False,
    wait: Annotated[
        str,
        typer.Option(
            "--wait",
            callback=any_case("dqlqr.live.runner:WAITS"),
            help="How the loop waits for each cycle: hybrid (sleep, then spin the last "
            "--wait-margin seconds; the default), sleep, or spin (a core busy all the run).",
        ),
    ] = "hybrid",
    wait_margin: Annotated[
        float | None,
        typer.Option(
            "--wait-margin",
            help="Seconds before each cycle the hybrid wait wakes, warms up and spins "
            "(default 0.0003).",
        ),
    ] = None,
    json_out: JsonOpt = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write the trace (.npz), also when the run stops early."),
    ] = None,
    view: Annotated[
        bool, typer.Option("--view", help="Show the arm live in meshcat (10 frames a second).")
    ] = False,
    host: HostOpt = "127.0.0.1",
    quiet: QuietOpt = False,
    *,
    overrides: dict[str, Any],
) -> None:
    """Run the controller live: read, compute, command, once per period on the monotonic clock.

    Prints the Table I metrics and the loop's timing (compute time, period, deadline misses).
    Every command is bounded by the URDF's velocity limits (the whole command scaled, its
    direction kept; [live] velocity_limits = false opts out). Ctrl-C, an arm error, an arm
    clock or joint reading that cannot be right, a non-finite command or --max-missed misses
    in a row stop the arm (zero command, stop()), write the trace so far and exit 130 (Ctrl-C)
    or 1.

    \b
    Examples:
      dqlqr run paper --arm sim --rate 1000 --duration 3 --json
      dqlqr run ur5.toml --rate 500 --out live.npz --max-missed 5
    """
    with guarded():
        from dqlqr import live
        from dqlqr.errors import InputError
        from dqlqr.live.runner import HYBRID_MARGIN

        if not view:
            refuse_typed(ctx, ("host",), VIEWER_ONLY)
        if wait != "hybrid":
            refuse_typed(
                ctx, ("wait_margin",), "the hybrid wait's margin; it goes with --wait hybrid"
            )
        scn = scenario_with_overrides(scenario, overrides)
        outputs = Outputs(scn.files())
        outputs.add("--out", out)
        seconds = scn.horizon if duration is None else duration
        # the controller first (an LQR plan can take seconds): the arm is made only then, and
        # from then on every way out stops it (dqlqr.live.run)
        with Progress(quiet) as bar:
            schedule = None
            if scn.controller_kind == "lqr" and scn.window is None:
                schedule = plan_with_progress(scn, bar)
            ctrl = scn.controller(schedule)
        try:
            the_arm = live.make_arm(arm, scn, duration=seconds)
        except InputError as exc:
            if exc.key != "arm":  # the arm's own input (ROS_DOMAIN_ID, ...) names itself
                raise
            raise fail(f"--{exc}") from None
        viewer = None
        options = {"max_missed": "--max-missed", "wait": "--wait", "wait_margin": "--wait-margin"}
        try:
            if view:
                from dqlqr.live.view import LiveView

                warn_host(host)
                viewer = LiveView(scn.robot, host=host).start(sys.stderr)
            result = live.run(
                scn,
                the_arm,
                rate=rate,
                duration=seconds,
                controller=ctrl,
                max_missed=max_missed,
                out=out,
                realtime=realtime,
                wait=wait,
                wait_margin=HYBRID_MARGIN if wait_margin is None else wait_margin,
                on_cycle=None if viewer is None else viewer.update,
            )
        except InputError as exc:
            option = options.get(exc.key or "", f"--{exc.key}")
            raise fail(f"{option}: {exc.reason}" if exc.key else str(exc)) from None
        finally:
            if viewer is not None:
                viewer.close()
        if result.exit_code == live.EXIT_INTERRUPTED:
            ignore_ctrl_c_from_now()
        _report(result, scn, arm, out, json_out, realtime)


def _report(
    result: Any, scn: Any, arm: str, out: Path | None, json_out: bool, realtime: bool
) -> None:
    """Say how the run went (warnings, the outcome line or the summary); the exit code."""
    from dqlqr import live

    report = _result(scn, result, arm, out)
    rt = result.trace.meta["realtime"]
    if realtime and not rt.get("granted"):
        warn(f"--realtime: not granted: {rt.get('reason')}")
    speed = result.safety["velocity"]
    if speed["scaled_cycles"]:
        warn(
            f"the controller asked joint {speed['peak_joint']} for {speed['peak_ratio']:.3g} "
            f"times its velocity limit (at t = {speed['peak_t']:.3f} s): "
            f"{speed['scaled_cycles']} of {report['cycles']} commands were scaled down to "
            "the URDF's velocity limits as a whole (the direction kept)"
        )
    # what simulate says of a finished run's constraints and contacts, said of this one too
    from dqlqr.feasibility import constraint_warnings, contact_warnings

    found = [*constraint_warnings(result.trace), *contact_warnings(result.trace)]
    for w in found:
        warn(w["message"])
    report["warnings"] = found
    if result.interrupted is not None:
        if json_out:
            emit_json(report)
        wrote = f"; wrote {out} ({report['cycles']} cycles)" if out is not None else ""
        if result.exit_code == live.EXIT_INTERRUPTED:
            typer.echo(f"dqlqr: interrupted: {result.interrupted}{wrote}", err=True)
        else:
            typer.echo(f"dqlqr: error: {result.interrupted}{wrote}", err=True)
        raise typer.Exit(code=result.exit_code)
    if json_out:
        emit_json(report)
    else:
        _print(report)


def _result(scn: Any, result: Any, arm: str, out: Path | None) -> dict[str, Any]:
    trace = result.trace
    return {
        "scenario": scn.name,
        "controller": scn.controller_kind,
        "robot": scn.robot.name,
        "arm": arm,
        "metrics": trace.meta.get("metrics", {}),
        "timing": result.timing,
        "cycles": int(trace.t.size),
        "rate": trace.meta["clock"]["rate"],
        "duration": trace.meta["clock"]["duration"],
        "realtime": trace.meta["realtime"],
        "interrupted": result.interrupted,
        "safety": result.safety,
        "constraints": trace.meta.get("constraints"),
        **contacts_report(trace),
        "outputs": {"out": str(out)} if out is not None else {},
    }


def _print(report: dict[str, Any]) -> None:

    t = report["timing"]
    typer.echo(
        f"{report['scenario']}: {report['robot']}, {report['controller']} on --arm "
        f"{report['arm']}, {t['cycles']} cycles at {report['rate']:g} Hz"
    )
    for key in ("error", "velocity", "final_error"):
        if key in report["metrics"]:
            typer.echo(f"  {key:18s} {report['metrics'][key]:12.6f}")
    typer.echo(
        f"  compute p50 {t.get('compute_p50_us', 0):.1f} us, p99 {t.get('compute_p99_us', 0):.1f}"
        f" us, max {t.get('compute_max_us', 0):.1f} us; period p99 "
        f"{t.get('period_p99_us', 0):.1f} us; {t['missed']} deadline misses"
        f" (--wait {t['wait']})"
    )
    if report["constraints"] is not None:
        typer.echo(f"  {constraints_text(report['constraints'], report['cycles'])}")
    if "contacts" in report:
        typer.echo(f"  {contacts_text(report['contacts'], report['cycles'], 'cycles')}")
    for option, path in report["outputs"].items():
        typer.echo(f"wrote {path} (--{option})")
