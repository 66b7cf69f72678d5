"""The ``dqlqr`` command line: thin commands that parse, call the library, and print."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from dqlqr_cli.common import Progress, emit_json, fail, guarded, warn
from dqlqr_cli.outputs import Outputs

if TYPE_CHECKING:
    from dqlqr.loop import Trace
    from dqlqr.planner import Schedule
    from dqlqr.scenario import Scenario

app = typer.Typer(
    name="dqlqr",
    help=(
        "Dual quaternion LQR trajectory tracking for robot arms: plan the optimal schedule, "
        "simulate the closed loop, compare with the classic controllers, and watch it in the "
        "browser."
    ),
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from dqlqr import __version__

        typer.echo(f"dqlqr {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Dual quaternion LQR trajectory tracking for robot arms."""


HostOpt = Annotated[
    str,
    typer.Option(
        "--host",
        help="The address the live viewer listens on: loopback (127.0.0.1) unless you opt in "
        "to more (0.0.0.0: every interface; anyone who can reach it can watch and send scene "
        "commands).",
    ),
]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Hide the progress bar.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
ScenarioArg = Annotated[
    str,
    typer.Argument(
        metavar="SCENARIO",
        help="A scenario TOML file, or a built-in scenario name (paper: the paper's Section IV).",
    ),
]
ROpt = Annotated[float | None, typer.Option("--r", help="Override [weights] r: R = r I8 (r > 0).")]
KOpt = Annotated[
    float | None, typer.Option("--k", help="Override [controller] k, the gain of K and K+FF.")
]
HorizonOpt = Annotated[float | None, typer.Option("--horizon", help="Override [time] horizon (s).")]
StepOpt = Annotated[
    float | None,
    typer.Option("--step", help="Override [time] step (s); it must divide the horizon."),
]
SolverOpt = Annotated[
    str | None,
    typer.Option(
        "--solver", help="Override [controller] solver: euler (the paper's), rk4 or lsoda."
    ),
]
ControllerOpt = Annotated[
    str | None,
    typer.Option("--controller", help="Override [controller] kind: lqr, k or kff."),
]

PlantOpt = Annotated[
    str | None,
    typer.Option(
        "--plant",
        help="Override [plant] kind: kinematic (the paper's: the joints follow the command "
        "exactly) or dynamic (a rigid-body arm behind a joint-velocity loop; needs inertias).",
    ),
]
PlantStepOpt = Annotated[
    float | None,
    typer.Option("--plant-step", help="Override [plant] step (s): divides the control step."),
]
InnerOpt = Annotated[
    str | None,
    typer.Option("--inner", help="Override [plant] inner: computed_torque or pd."),
]
BandwidthOpt = Annotated[
    float | None,
    typer.Option("--bandwidth", help="Override [plant] bandwidth (rad/s) of the velocity loop."),
]
LatencyOpt = Annotated[
    int | None,
    typer.Option("--latency", help="Override [plant] latency (whole control periods)."),
]
NoiseOpt = Annotated[
    float | None,
    typer.Option("--noise", help="Override [plant] noise (rad, std of the measured joints)."),
]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Override [plant] seed (noise).")]
TorqueLimitsOpt = Annotated[
    bool | None,
    typer.Option(
        "--torque-limits/--no-torque-limits",
        help="Override [plant] torque_limits: clip the torques to the URDF's effort, or not.",
    ),
]


@app.command()
def robots(
    json_out: JsonOpt = False,
    urdf: Annotated[
        Path | None,
        typer.Option(
            "--urdf", help="Describe this URDF instead: its joints (types, limits) and frames."
        ),
    ] = None,
) -> None:
    """List the built-in robots: name, DOF, tool frame, source (or describe one URDF).

    \b
    Examples:
      dqlqr robots --json
      dqlqr robots --urdf arm.urdf
    """
    with guarded():
        if urdf is not None:
            _describe_urdf(urdf, json_out)
            return
        from dqlqr.robot import BUILTINS, load_robot

        rows = []
        for spec in BUILTINS.values():
            robot = load_robot(spec.name)
            rows.append(
                {
                    "name": spec.name,
                    "dof": robot.nv,
                    "nq": robot.nq,
                    "frame": spec.frame,
                    "source": spec.source,
                    "description": spec.description,
                }
            )
        if json_out:
            emit_json({"robots": rows})
            return
        typer.echo(f"{'name':16s} {'DOF':>3s}  {'tool frame':16s} {'source':20s} description")
        for r in rows:
            typer.echo(
                f"{r['name']:16s} {r['dof']:3d}  {r['frame']:16s} {r['source']:20s} "
                f"{r['description']}"
            )


def _describe_urdf(path: Path, json_out: bool) -> None:
    """``robots --urdf``: what a user needs to write ``[robot] frame`` and ``q0``."""
    from dqlqr.robot import describe_urdf

    info = describe_urdf(path)
    if json_out:
        emit_json(info)
        return
    typer.echo(
        f"{path}: robot {info['robot']!r}, {info['nv']} joints (q0: {info['nv']} joint angles"
        + (f", or {info['nq']} coordinates" if info["nq"] != info["nv"] else "")
        + ")"
    )
    typer.echo(f"  {'joint':28s} {'type':11s} {'lower':>9s} {'upper':>9s} {'velocity':>9s}")
    for j in info["joints"]:
        cells = [_limit_text(j[k]) for k in ("lower", "upper", "velocity")]
        typer.echo(f"  {j['name']:28s} {j['type']:11s} " + " ".join(f"{c:>9s}" for c in cells))
    typer.echo(f"frames a joint moves (candidates for [robot] frame): {', '.join(info['frames'])}")


def _limit_text(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


@app.command()
def reproduce(
    json_out: JsonOpt = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Folder for fig1.png and fig2.png.")
    ] = None,
    html: Annotated[
        Path | None, typer.Option("--html", help="Folder for one offline HTML per controller.")
    ] = None,
    step: Annotated[
        float,
        typer.Option(
            "--step",
            help="The grid step (s): 0.01, the reading that reproduces all of Table I; 0.001, "
            "the first reading (with --feedforward current).",
        ),
    ] = 0.01,
    feedforward: Annotated[
        str,
        typer.Option(
            "--feedforward",
            help="K+FF's feed-forward vec(x* dh_d): desired (x = h_d) or current (x = h, the "
            "literal formula).",
        ),
    ] = "desired",
    solver: Annotated[
        str | None,
        typer.Option(
            help="Riccati integration: euler, rk4 or lsoda; default rk4 above 1 ms, euler "
            "(the paper's finite difference) at 1 ms and finer."
        ),
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Regenerate the paper's Section IV: Table I beside the paper's values.

    Runs the COMAU Smart Six from theta0 on the paper's reference for 3 s at 10 ms with
    DQ-LQR (r = 0.1, 0.05, 0.001) and the K and K+FF controllers (k = 10). Err., Vel. and
    Acc. are the metrics error, velocity and speed_variation.

    Example: dqlqr reproduce --plot figs --html figs; the first reading: dqlqr reproduce
    --step 0.001 --feedforward current
    """
    with guarded():
        for folder, flag in ((plot, "--plot"), (html, "--html")):
            if folder is not None and not folder.is_dir():
                raise fail(f"{flag} {folder}: the output folder does not exist")
        from dqlqr import paper

        with Progress(quiet) as bar:
            traces = paper.run(
                step=step,
                feedforward=feedforward,
                solver=solver,
                progress=bar.update if bar.enabled else None,
            )
        table = paper.rows(traces)
        if plot is not None:
            from dqlqr.viz import figures

            by_slug = {case.slug: tr for case, tr in traces.items()}
            figures.figure1(
                {c.label: traces[c] for c in paper.CASES if c.controller == "lqr"},
                plot / "fig1.png",
            )
            figures.figure2(
                by_slug["lqr_r0.001"], by_slug["k_k10"], by_slug["kff_k10"], plot / "fig2.png"
            )
        if html is not None:
            from dqlqr.viz import playback

            for case, trace in traces.items():
                playback.write_html(html / f"{case.slug}.html", None, trace)
        used = paper.default_solver(step) if solver is None else solver
        if json_out:
            emit_json(
                {
                    "rows": table,
                    "step": step,
                    "feedforward": feedforward,
                    "solver": used,
                    "row_metrics": {
                        key: {"metric": name, "definition": paper.ROW_DEFINITIONS[key]}
                        for key, name in paper.ROW_METRICS.items()
                    },
                    "acceleration_note": paper.ACCELERATION_NOTE,
                }
            )
            return
        typer.echo("Table I: integral norms over [0, 3] s (ours, the paper's, difference)")
        typer.echo(f"step {step:g} s, K+FF feed-forward {feedforward}, Riccati solver {used}")
        typer.echo(paper.format_table(table))
        typer.echo("")
        typer.echo(textwrap.fill(paper.ACCELERATION_NOTE, width=96))


def _scenario(
    name: str,
    *,
    r: float | None = None,
    k: float | None = None,
    horizon: float | None = None,
    step: float | None = None,
    solver: str | None = None,
    controller: str | None = None,
    limits: bool | None = None,
    plant: str | None = None,
    plant_options: dict[str, Any] | None = None,
) -> Scenario:
    """Load the scenario and apply the command line's overrides (errors name the option)."""
    from dqlqr.errors import DqlqrError
    from dqlqr.scenario import load_scenario

    scn = load_scenario(name, run_horizon=horizon)
    try:
        return scn.with_overrides(
            r=r,
            k=k,
            horizon=horizon,
            step=step,
            solver=solver,
            controller=controller,
            limits=limits,
            plant=plant,
            plant_options=plant_options,
        )
    except DqlqrError as exc:
        raise fail(f"--{exc}") from None


def _load_schedule(path: Path, scn: Scenario) -> Schedule:
    """Read ``--schedule`` and check that it was planned for this scenario."""
    from dqlqr.errors import ScheduleError
    from dqlqr.planner import Schedule

    if scn.controller_kind != "lqr":
        raise fail(
            f"--schedule {path}: only the lqr controller plays a schedule, this run's controller "
            f"is {scn.controller_kind!r}"
        )
    _refuse_other_kind(path, "--schedule", "a schedule", "written by `dqlqr plan -o`")
    schedule = Schedule.load(path)
    try:
        scn.check_schedule(schedule)
    except ScheduleError as exc:
        raise fail(f"--schedule {path}: not planned for {scn.name}: {exc}") from None
    return schedule


def _refuse_other_kind(path: Path, option: str, kind: str, made_by: str) -> None:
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


def _plan(scn: Scenario, bar: Progress) -> Schedule:
    bar.update("plan", 0, 1)
    schedule = scn.plan()
    bar.update("plan", 1, 1)
    return schedule


@app.command()
def plan(
    scenario: ScenarioArg = "paper",
    out: Annotated[
        Path,
        typer.Option("--out", "-o", help="The schedule file to write (.npz)."),
    ] = ...,  # type: ignore[assignment]
    r: ROpt = None,
    horizon: HorizonOpt = None,
    step: StepOpt = None,
    solver: SolverOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Solve the Riccati and feed-forward equations (Eq. (13)) into a schedule file.

    The schedule depends only on the scenario's reference, weights, grid and solver (and a
    modelled base drift), never on the robot; it records a hash of each, so that
    `dqlqr simulate --schedule` refuses it for another scenario.

    \b
    Examples:
      dqlqr plan paper -o schedule.npz
      dqlqr plan scenario.toml -o schedule.npz --r 0.05 --solver lsoda
    """
    with guarded():
        scn = _scenario(scenario, r=r, horizon=horizon, step=step, solver=solver)
        outputs = Outputs(scn.files())
        outputs.add("--out", out)
        scn.check_memory(plan_only=True)
        with Progress(quiet) as bar:
            schedule = _plan(scn, bar)
        with outputs.writing() as staged:
            schedule.save(staged("--out"))
        meta = schedule.meta
        if json_out:
            emit_json(
                {
                    "schedule": str(out),
                    "scenario": scn.name,
                    "steps": schedule.n_steps,
                    "horizon": schedule.horizon,
                    "step": schedule.step,
                    "solver": meta["solver"],
                    "weights": meta["weights"],
                    "trajectory": meta["trajectory"],
                    "reference_hash": meta["reference_hash"],
                    "weights_hash": meta["weights_hash"],
                    "disturbance_hash": meta["disturbance_hash"],
                }
            )
            return
        typer.echo(
            f"planned {scn.name}: {schedule.n_steps} steps of {schedule.step:g} s "
            f"(solver {meta['solver']}, r = {_gain_text(meta['weights']['r'])}) -> {out}"
        )


@app.command()
def simulate(
    scenario: ScenarioArg = "paper",
    schedule_path: Annotated[
        Path | None,
        typer.Option(
            "--schedule", help="Play this schedule (from `dqlqr plan`) instead of planning."
        ),
    ] = None,
    controller: ControllerOpt = None,
    r: ROpt = None,
    k: KOpt = None,
    horizon: HorizonOpt = None,
    step: StepOpt = None,
    solver: SolverOpt = None,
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
    limits: Annotated[
        bool | None,
        typer.Option(
            "--limits/--no-limits",
            help="Enforce the joint limits ([limits], else the URDF's), or none. The paper's "
            "experiment has none.",
        ),
    ] = None,
    plant: PlantOpt = None,
    plant_step: PlantStepOpt = None,
    inner: InnerOpt = None,
    bandwidth: BandwidthOpt = None,
    latency: LatencyOpt = None,
    noise: NoiseOpt = None,
    seed: SeedOpt = None,
    torque_limits: TorqueLimitsOpt = None,
    host: HostOpt = "127.0.0.1",
    quiet: QuietOpt = False,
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
    """
    with guarded():
        scn = _scenario(
            scenario,
            r=r,
            k=k,
            horizon=horizon,
            step=step,
            solver=solver,
            controller=controller,
            limits=limits,
            plant=plant,
            plant_options={
                "step": plant_step,
                "inner": inner,
                "bandwidth": bandwidth,
                "latency": latency,
                "noise": noise,
                "seed": seed,
                "torque_limits": torque_limits,
            },
        )
        outputs = Outputs({**scn.files(), "the --schedule": schedule_path})
        outputs.add("--out", out)
        outputs.add("--csv", csv)
        outputs.add("--plot", plot)
        outputs.add("--html", html)
        schedule = _load_schedule(schedule_path, scn) if schedule_path is not None else None
        scn.check_memory()
        with Progress(quiet) as bar:
            if scn.controller_kind == "lqr" and schedule is None:
                schedule = _plan(scn, bar)
            ctrl = scn.controller(schedule)
            trace = scn.simulate(ctrl, progress=bar.bind("simulate"))
        _write_trace(outputs, scn, trace)
        result = _result(scn, trace, schedule_path, schedule, outputs)
        from dqlqr.feasibility import reference_warnings

        result["warnings"] = reference_warnings(trace, scn.robot, sigma_threshold=scn.threshold)
        for w in result["warnings"]:
            warn(w["message"])
        if json_out:
            emit_json(result)
        else:
            _print_result(result)
        if view:
            from dqlqr.viz import playback

            _warn_host(host)
            playback.serve(scn.robot, trace, out=sys.stderr if json_out else None, host=host)


def _write_trace(outputs: Outputs, scn: Scenario, trace: Trace) -> None:
    if not outputs:
        return
    with outputs.writing() as staged:
        if "--out" in outputs:
            trace.save(staged("--out"))
        if "--csv" in outputs:
            trace.save_csv(staged("--csv"), scn.robot)
        if "--plot" in outputs:
            from dqlqr.viz import figures

            figures.plot_trace({_label(scn): trace}, staged("--plot"))
        if "--html" in outputs:
            from dqlqr.viz import playback

            playback.write_html(staged("--html"), scn.robot, trace)


def _label(scn: Scenario) -> str:
    if scn.controller_kind == "lqr":
        return f"LQR r={_gain_text(scn.gain())}"
    return f"{'K' if scn.controller_kind == 'k' else 'K+FF'} k={scn.k:g}"


def _gain_text(gain: Any) -> str:
    return f"{gain:g}" if isinstance(gain, int | float) else "(time-varying or matrix)"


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
        # the solver that made the schedule played, not the command line's
        "solver": schedule.meta.get("solver") if schedule is not None else None,
        "robot": scn.robot.name,
        "metrics": m,
        "cost": trace.meta["cost"],
        "final_error": m["final_error"],
        "steps": int(trace.t.size - 1),
        "horizon": scn.horizon,
        "step": scn.step,
        "schedule": str(schedule_path) if schedule_path is not None else None,
        "limits": trace.meta["limits"],
        "plant": trace.meta.get("plant", {"kind": "kinematic"}),
        "outputs": {option.lstrip("-"): str(path) for option, path in outputs.items()},
    }


_METRIC_NOTES = {
    "error": 'integral of ||e|| dt (Table I "Err.")',
    "velocity": 'integral of ||u|| dt (Table I "Vel.")',
    "speed_variation": 'tau sum | ||u_k|| - ||u_(k-1)|| | (Table I "Acc.")',
    "command_variation": "sum ||u_k - u_(k-1)||, u_(-1) = 0: integral of ||du/dt|| dt",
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
    what = (
        f"r = {_gain_text(gain)}, solver {result['solver']}" if ctrl == "lqr" else f"k = {gain:g}"
    )
    typer.echo(
        f"{result['scenario']}: {result['robot']}, {ctrl} ({what}), "
        f"{result['steps']} steps of {result['step']:g} s"
    )
    for key, value in result["metrics"].items():
        typer.echo(f"  {key:18s} {value:12.6f}  {_METRIC_NOTES.get(key, '')}".rstrip())
    typer.echo(f"  {'cost':18s} {result['cost']:12.6g}  {_COST_NOTE}")
    typer.echo(f"  {_limits_text(result['limits'], result['steps'])}")
    for option, path in result["outputs"].items():
        typer.echo(f"wrote {path} (--{option})")


def _limits_text(limits: dict[str, Any], steps: int) -> str:
    if limits["enforced"]:
        return (
            f"joint limits: velocity scaled on {limits['velocity_limited_steps']} of {steps} "
            f"steps, a joint stopped at a position limit on {limits['position_limited_steps']}"
        )
    over = limits["steps_over_urdf_velocity_limits"]
    return f"joint limits: not enforced (--limits); above the URDF's speeds on {over} steps"


@app.command()
def optimality(
    scenario: ScenarioArg = "paper",
    controller: ControllerOpt = None,
    r: ROpt = None,
    k: KOpt = None,
    horizon: HorizonOpt = None,
    step: StepOpt = None,
    solver: SolverOpt = None,
    cold: Annotated[
        bool,
        typer.Option("--cold", help="Start the solver from rest at q0, not from the run."),
    ] = False,
    eps: Annotated[
        float | None,
        typer.Option(
            "--eps", help="The joint-speed regulariser tau eps ||qdot||^2 (default 1e-06)."
        ),
    ] = None,
    max_iterations: Annotated[
        int | None,
        typer.Option(
            "--max-iterations", help="FDDP's budget (default 100 warm, 1000 with --cold)."
        ),
    ] = None,
    json_out: JsonOpt = False,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Draw the run's and the optimum's error and effort (.png)."),
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """How far from optimal is the run? Solve the nonlinear problem of the same cost.

    Runs the scenario's controller, then solves the same cost J on the real kinematics with
    Crocoddyl's FDDP, warm-started from that run (--cold: from rest), and prints J of both, the
    gap (J_run - J_opt) / J_run, Err. and Vel. of both (u = -N qdot, the velocity the arm
    realises), the iterations, the time and whether the solver converged (exit 1 if not).
    Needs the extra: pip install "dqlqr[optimal]".

    \b
    Examples:
      dqlqr optimality
      dqlqr optimality paper --controller kff --json
      dqlqr optimality scenario.toml --cold --plot optimum.png
    """
    with guarded():
        from dqlqr.optimality import DEFAULT_EPS, check_options, require_crocoddyl
        from dqlqr.optimality import optimality as solve_optimality

        require_crocoddyl()
        eps = DEFAULT_EPS if eps is None else eps
        check_options(
            eps=eps,
            max_iterations=1 if max_iterations is None else max_iterations,
            names={"eps": "--eps", "max_iterations": "--max-iterations"},
        )
        scn = _scenario(
            scenario,
            r=r,
            k=k,
            horizon=horizon,
            step=step,
            solver=solver,
            controller=controller,
        )
        outputs = Outputs(scn.files())
        outputs.add("--plot", plot)
        with Progress(quiet) as bar:
            result = solve_optimality(
                scn,
                cold=cold,
                eps=eps,
                max_iterations=max_iterations,
                progress=bar.update if bar.enabled else None,
            )
        report = result.to_json()
        if plot is not None and report["optimum"]["converged"]:
            with outputs.writing() as staged:
                result.plot(staged("--plot"))
        if json_out:
            emit_json(report)
        else:
            _print_optimality(scn, result, report, plot)
        if not report["optimum"]["converged"]:
            raise fail(
                f"the solver did not converge in {report['optimum']['iterations']} iterations "
                "(the optimum's numbers above are where it stopped, not an optimum); try "
                "--max-iterations, or a larger --eps",
                code=1,
            )


def _print_optimality(
    scn: Scenario, result: Any, report: dict[str, Any], plot: Path | None
) -> None:
    run, opt = report["run"], report["optimum"]
    start = "cold start (rest at q0)" if result.cold else "warm start from the run"
    typer.echo(
        f"{scn.name}: {scn.robot.name}, {_label(scn)}, {scn.n_steps} steps of {scn.step:g} s; "
        f"Crocoddyl FDDP, {start}, eps = {result.eps:g}"
    )
    typer.echo(f"  {'':22s} {'run':>12s} {'optimum':>12s}")
    for key, note in (
        ("cost", "J"),
        ("error", 'integral of ||e|| dt ("Err.")'),
        ("velocity", 'integral of ||u|| dt, u = -N qdot ("Vel.")'),
    ):
        typer.echo(f"  {key:22s} {run[key]:12.6g} {opt[key]:12.6g}  {note}")
    typer.echo(f"  gap (J_run - J_opt) / J_run = {100 * report['gap']:.4g}%")
    state = "converged" if opt["converged"] else "did NOT converge"
    typer.echo(f"  solver: {state} in {opt['iterations']} iterations, {report['seconds']:.2f} s")
    if plot is not None and opt["converged"]:
        typer.echo(f"wrote {plot} (--plot)")


@app.command()
def view(
    trace_path: Annotated[
        Path, typer.Argument(metavar="TRACE.npz", help="A trace written by simulate --out.")
    ],
    html: Annotated[
        Path | None,
        typer.Option("--html", help="Write one offline HTML file instead of serving it live."),
    ] = None,
    open_browser: Annotated[
        bool, typer.Option("--open", help="Open the live view in the default browser.")
    ] = False,
    port: Annotated[
        int | None, typer.Option("--port", help="The web port of the live meshcat server.")
    ] = None,
    host: HostOpt = "127.0.0.1",
    package_dir: Annotated[
        list[Path] | None,
        typer.Option(
            "--package-dir",
            help="Where the trace's URDF and its meshes are now, if they moved (repeatable).",
        ),
    ] = None,
) -> None:
    """Play a saved trace in meshcat: live in the browser until Ctrl-C, or as one HTML file.

    \b
    Examples:
      dqlqr view trace.npz --open
      dqlqr view trace.npz --html play.html
      dqlqr view trace.npz --package-dir ~/robots/my_arm_description
    """
    with guarded():
        outputs = Outputs({"the trace": trace_path})
        outputs.add("--html", html)
        trace = _load_trace(trace_path)
        from dqlqr.robot import robot_from_spec
        from dqlqr.viz import playback

        spec = trace.meta.get("robot")
        robot = robot_from_spec(spec, package_dirs=package_dir or None) if spec else None
        if html is not None:
            with outputs.writing() as staged:
                playback.write_html(staged("--html"), robot, trace)
            typer.echo(f"wrote {html}")
            return
        _warn_host(host)
        playback.serve(robot, trace, open_browser=open_browser, port=port, host=host)


def _warn_host(host: str) -> None:
    """A warning on stderr when the live viewer listens beyond loopback (``--host``)."""
    from dqlqr.viz import playback

    if not playback.is_loopback(playback.check_host(host)):
        warn(
            f"--host {host}: the viewer listens beyond this machine; anyone who can reach "
            f"{host} can watch the run and send the scene commands"
        )


def _load_trace(path: Path) -> Trace:
    from dqlqr.loop import Trace

    _refuse_other_kind(path, "", "a trace", "written by `dqlqr simulate --out`")
    return Trace.load(path)


def _register_sweep() -> None:
    from dqlqr_cli.sweep import sweep

    app.command(name="sweep")(sweep)


_register_sweep()


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:  # outside a command's guard (while parsing, importing)
        typer.echo("dqlqr: interrupted", err=True)
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
