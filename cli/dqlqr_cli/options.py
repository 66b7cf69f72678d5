"""The options several commands share (their types and help texts), and the decorator that
gives a command the options overriding keys of its scenario (:func:`scenario_options`)."""

from __future__ import annotations

import functools
import importlib
import inspect
from collections.abc import Callable
from typing import Annotated, Any

import typer

from dqlqr_cli.common import warn


def any_case(choices: str) -> Callable[[str | None], str | None]:
    """The callback of an option that takes one of the names ``choices`` in any case.

    It gives the value as the name it matches in any case (``RK4`` is ``rk4``:
    :func:`dqlqr.scenario.spec.choice_of`), else as typed, for the library's message of what
    is expected. ``choices`` is ``"module:NAME"``, a tuple of names imported only when the
    option is given (``--help`` imports none of the library).
    """

    def fold(value: str | None) -> str | None:
        if value is None:
            return None
        from dqlqr.scenario.spec import choice_of

        module, _, name = choices.partition(":")
        return choice_of(value, tuple(getattr(importlib.import_module(module), name)))

    return fold


HostOpt = Annotated[
    str,
    typer.Option(
        "--host",
        help="The address the live viewer listens on: loopback (127.0.0.1) unless you opt in "
        "to more (0.0.0.0: every interface; anyone who can reach it can watch and send scene "
        "commands).",
    ),
]
#: Why ``--host`` is refused without ``--view`` (:func:`dqlqr_cli.common.refuse_typed`).
VIEWER_ONLY = "the live viewer's address; it goes with --view"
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
RateWeightOpt = Annotated[
    float | None,
    typer.Option(
        "--rate-weight",
        help="Override [weights] rate: the rate-penalised LQR, W = w I8 (w > 0) weighs du/dt.",
    ),
]
FeedforwardOpt = Annotated[
    bool | None,
    typer.Option(
        "--feedforward/--no-feedforward",
        help="Override [controller] feedforward for lqr: the feed-forward LQR, "
        "u = -(c + d) - R^-1 P e (R weighs the deviation from the reference's own motion).",
    ),
]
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
        "--solver",
        callback=any_case("dqlqr.planner:SOLVERS"),
        help="Override [controller] solver: euler (the paper's), rk4 or lsoda.",
    ),
]
ControllerOpt = Annotated[
    str | None,
    typer.Option(
        "--controller",
        callback=any_case("dqlqr.scenario.spec:CONTROLLERS"),
        help="Override [controller] kind: lqr, k or kff.",
    ),
]

PlantOpt = Annotated[
    str | None,
    typer.Option(
        "--plant",
        callback=any_case("dqlqr.scenario.spec:PLANTS"),
        help="Override [plant] kind: kinematic (the paper's: the joints follow the command "
        "exactly), dynamic (a rigid-body arm behind a joint-velocity loop; needs inertias) or "
        "mujoco (the same loop, the arm's URDF in MuJoCo: pip install dqlqr[mujoco]).",
    ),
]
IntegratorOpt = Annotated[
    str | None,
    typer.Option(
        "--integrator",
        callback=any_case("dqlqr.loop.mujoco:INTEGRATORS"),
        help="Override [plant] integrator (mujoco): euler, implicitfast, implicit or rk4.",
    ),
]
PlantStepOpt = Annotated[
    float | None,
    typer.Option("--plant-step", help="Override [plant] step (s): divides the control step."),
]
InnerOpt = Annotated[
    str | None,
    typer.Option(
        "--inner",
        callback=any_case("dqlqr.loop.plant:INNER_LOOPS"),
        help="Override [plant] inner: computed_torque or pd.",
    ),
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
LimitsOpt = Annotated[
    bool | None,
    typer.Option(
        "--limits/--no-limits",
        help="Enforce the joint limits ([limits], else the URDF's), or none. The paper's "
        "experiment has none.",
    ),
]


#: The options that override a key of the scenario, by the name of their parameter, in the
#: order the help lists them. Each defaults to None: the scenario's value. A command takes the
#: ones it reads (:func:`scenario_options`) and hands them, as they came, to
#: :func:`dqlqr_cli.loading.scenario_with_overrides`; a new override is one entry here (and its
#: keyword of :meth:`dqlqr.scenario.Scenario.with_overrides`).
SCENARIO_OPTIONS: dict[str, Any] = {
    "controller": ControllerOpt,
    "robot": RobotOpt,
    "r": ROpt,
    "rate_weight": RateWeightOpt,
    "feedforward": FeedforwardOpt,
    "k": KOpt,
    "horizon": HorizonOpt,
    "step": StepOpt,
    "solver": SolverOpt,
    "limits": LimitsOpt,
    "plant": PlantOpt,
    "plant_step": PlantStepOpt,
    "inner": InnerOpt,
    "bandwidth": BandwidthOpt,
    "latency": LatencyOpt,
    "noise": NoiseOpt,
    "seed": SeedOpt,
    "torque_limits": TorqueLimitsOpt,
    "integrator": IntegratorOpt,
}

#: The overrides of a run of the scenario's controller (``run``, ``optimality``).
CONTROL = ("controller", "r", "rate_weight", "feedforward", "k", "horizon", "step", "solver")

#: The overrides of the plant a simulated run drives (``simulate``).
PLANT = (
    "limits",
    "plant",
    "plant_step",
    "inner",
    "bandwidth",
    "latency",
    "noise",
    "seed",
    "torque_limits",
    "integrator",
)


def scenario_options(*names: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Give a command the scenario options ``names`` (keys of :data:`SCENARIO_OPTIONS`).

    The command takes a keyword-only parameter ``overrides``, and receives the options in it
    as one dict, ``{name: value}`` (None for an option not given), for
    :func:`~dqlqr_cli.loading.scenario_with_overrides`. Typer reads a command's options from its
    signature: the decorated command's has the options in place of ``overrides``, right after
    its parameter ``scenario`` (the SCENARIO argument), in the order of
    :data:`SCENARIO_OPTIONS`, and so has its help.
    """
    unknown = set(names) - set(SCENARIO_OPTIONS)
    assert not unknown, f"not scenario options: {sorted(unknown)}"

    def decorate(command: Callable[..., None]) -> Callable[..., None]:
        signature = inspect.signature(command, eval_str=True)
        params = [p for p in signature.parameters.values() if p.name != "overrides"]
        shared = [
            inspect.Parameter(
                name,
                inspect.Parameter.POSITIONAL_OR_KEYWORD,
                default=None,
                annotation=SCENARIO_OPTIONS[name],
            )
            for name in SCENARIO_OPTIONS
            if name in names
        ]
        at = [p.name for p in params].index("scenario") + 1
        params[at:at] = shared

        @functools.wraps(command)
        def with_options(**kwargs: Any) -> None:
            overrides = {name: kwargs.pop(name) for name in names}
            command(**kwargs, overrides=overrides)

        with_options.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        with_options.__annotations__ = {p.name: p.annotation for p in params}
        return with_options

    return decorate


def warn_host(host: str) -> None:
    """A warning on stderr when the live viewer listens beyond loopback (``--host``)."""
    from dqlqr.viz import playback

    if not playback.is_loopback(playback.check_host(host)):
        warn(
            f"--host {host}: the viewer listens beyond this machine; anyone who can reach "
            f"{host} can watch the run and send the scene commands"
        )
