"""The options several commands share (their types and help texts)."""

from __future__ import annotations

from typing import Annotated

import typer

from dqlqr_cli.common import warn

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
RobotOpt = Annotated[
    str | None,
    typer.Option(
        "--robot",
        help="Run on this built-in arm instead (dqlqr robots), from its home, with the "
        "paper's reference placed at its pose there.",
    ),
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
        "exactly), dynamic (a rigid-body arm behind a joint-velocity loop; needs inertias) or "
        "mujoco (the same loop, the arm's URDF in MuJoCo: pip install dqlqr[mujoco]).",
    ),
]
IntegratorOpt = Annotated[
    str | None,
    typer.Option(
        "--integrator",
        help="Override [plant] integrator (mujoco): euler, implicitfast, implicit or rk4.",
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


def warn_host(host: str) -> None:
    """A warning on stderr when the live viewer listens beyond loopback (``--host``)."""
    from dqlqr.viz import playback

    if not playback.is_loopback(playback.check_host(host)):
        warn(
            f"--host {host}: the viewer listens beyond this machine; anyone who can reach "
            f"{host} can watch the run and send the scene commands"
        )
