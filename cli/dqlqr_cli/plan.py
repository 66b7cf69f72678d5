"""``dqlqr plan``: the Riccati and feed-forward equations solved into a schedule file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from dqlqr_cli.common import Progress, emit_json, fail, guarded
from dqlqr_cli.loading import gain_text, plan_with_progress, scenario_with_overrides
from dqlqr_cli.options import JsonOpt, QuietOpt, ScenarioArg, scenario_options
from dqlqr_cli.outputs import Outputs


@scenario_options("r", "rate_weight", "feedforward", "horizon", "step", "solver")
def plan(
    scenario: ScenarioArg = "paper",
    out: Annotated[
        Path,
        typer.Option("--out", "-o", help="The schedule file to write (.npz)."),
    ] = ...,  # type: ignore[assignment]
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    *,
    overrides: dict[str, Any],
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
        scn = scenario_with_overrides(scenario, overrides, plan_only=True)
        if scn.window is not None:
            raise fail(
                f"{scn.name}: [controller] window: a receding-horizon controller plans its own "
                "windows as it runs and plays no schedule; this command plans the whole horizon "
                "(drop the window to plan it)"
            )
        outputs = Outputs(scn.files())
        outputs.add("--out", out)
        scn.check_memory(plan_only=True)
        with Progress(quiet) as bar:
            schedule = plan_with_progress(scn, bar)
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
            f"(solver {meta['solver']}, r = {gain_text(meta['weights']['r'])}{_family(meta)}) "
            f"-> {out}"
        )


def _family(meta: dict[str, Any]) -> str:
    """``, W = 1e-05, feed-forward`` for a member of the LQR family ('' for the paper's)."""
    w = meta["weights"]
    rate = f", W = {gain_text(w['rate'])}" if "rate" in w else ""
    return rate + (", feed-forward" if w.get("feedforward") else "")
