"""``dqlqr run``: the controller live on an arm's clock (the built-in simulated arm, or another)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from dqlqr_cli.common import emit_json, fail, guarded, refuse_typed, warn
from dqlqr_cli.loading import scenario_with_overrides
from dqlqr_cli.options import (
    CONTROL,
    VIEWER_ONLY,
    HostOpt,
    JsonOpt,
    ScenarioArg,
    any_case,
    scenario_options,
    warn_host,
)
from dqlqr_cli.outputs import Outputs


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
    json_out: JsonOpt = False,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write the trace (.npz), also when the run stops early."),
    ] = None,
    view: Annotated[
        bool, typer.Option("--view", help="Show the arm live in meshcat (10 frames a second).")
    ] = False,
    host: HostOpt = "127.0.0.1",
    *,
    overrides: dict[str, Any],
) -> None:
    """Run the controller live: read, compute, command, once per period on the monotonic clock.

    Prints the Table I metrics and the loop's timing (compute time, period, deadline misses).
    Ctrl-C, an arm error, a non-finite command or --max-missed misses in a row stop the arm
    (zero command, stop()), write the trace so far and exit 130 (Ctrl-C) or 1.

    \b
    Examples:
      dqlqr run paper --arm sim --rate 1000 --duration 3 --json
      dqlqr run ur5.toml --rate 500 --out live.npz --max-missed 5
    """
    with guarded():
        from dqlqr import live
        from dqlqr.errors import InputError

        if not view:
            refuse_typed(ctx, ("host",), VIEWER_ONLY)
        scn = scenario_with_overrides(scenario, overrides)
        outputs = Outputs(scn.files())
        outputs.add("--out", out)
        seconds = scn.horizon if duration is None else duration
        try:
            the_arm = live.make_arm(arm, scn, duration=seconds)
        except InputError as exc:
            if exc.key != "arm":  # the arm's own input (ROS_DOMAIN_ID, ...) names itself
                raise
            raise fail(f"--{exc}") from None
        ctrl = scn.controller()
        viewer = None
        if view:
            from dqlqr.live.view import LiveView

            warn_host(host)
            viewer = LiveView(scn.robot, host=host).start(sys.stderr)
        try:
            result = live.run(
                scn,
                the_arm,
                rate=rate,
                duration=seconds,
                controller=ctrl,
                max_missed=max_missed,
                out=out,
                realtime=realtime,
                on_cycle=None if viewer is None else viewer.update,
            )
        except InputError as exc:
            raise fail(f"--{exc}".replace("--max_missed", "--max-missed")) from None
        finally:
            if viewer is not None:
                viewer.close()
        report = _result(scn, result, arm, out)
        rt = result.trace.meta["realtime"]
        if realtime and not rt.get("granted"):
            warn(f"--realtime: not granted: {rt.get('reason')}")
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
    )
    for option, path in report["outputs"].items():
        typer.echo(f"wrote {path} (--{option})")
