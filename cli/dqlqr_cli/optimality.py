"""``dqlqr optimality``: the run's cost against the nonlinear optimum (Crocoddyl)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from dqlqr_cli.common import Progress, emit_json, fail, guarded
from dqlqr_cli.loading import run_label, scenario_with_overrides
from dqlqr_cli.options import CONTROL, JsonOpt, QuietOpt, ScenarioArg, scenario_options
from dqlqr_cli.outputs import Outputs

if TYPE_CHECKING:
    from dqlqr.scenario import Scenario


@scenario_options(*CONTROL)
def optimality(
    scenario: ScenarioArg = "paper",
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
    *,
    overrides: dict[str, Any],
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
        scn = scenario_with_overrides(scenario, overrides)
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
        f"{scn.name}: {scn.robot.name}, {run_label(scn)}, {scn.n_steps} steps of {scn.step:g} s; "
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
    compared = report["compared"]
    typer.echo(f"  the optimum is of {compared['optimum']}")
    if compared["run_only"]:
        typer.echo(
            f"  the run had {' and '.join(compared['run_only'])}, which the optimum has not: the "
            "gap counts their cost with the controller's"
        )
    if not opt["converged"]:
        state = f"did NOT converge in {opt['iterations']} iterations"
    elif opt["iterations"] == 0:
        start = "rest at q0" if result.cold else "the run"
        state = f"its start ({start}) already met the stopping test: no iteration"
    else:
        state = f"converged in {opt['iterations']} iterations"
    typer.echo(f"  solver: {state}, {report['seconds']:.2f} s")
    if plot is not None and opt["converged"]:
        typer.echo(f"wrote {plot} (--plot)")
