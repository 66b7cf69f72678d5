"""``dqlqr robots``: the built-in robots, or one URDF described."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from dqlqr_cli.common import emit_json, guarded
from dqlqr_cli.options import JsonOpt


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
