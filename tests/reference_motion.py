"""A smooth analytic reference in the UR5's workspace, and files of its samples (test helper).

The motion starts at the UR5's tool pose at :data:`UR5_TARGET`: the tool runs a circle of
radius ``radius`` in a horizontal plane while turning back and forth by ``swing`` radians
about a fixed axis of the tool,

    ``p(t) = p0 + radius (cos(pi t) - 1, sin(pi t), 0)``,
    ``r(t) = r0 (cos(a/2) + sin(a/2) n)``,  ``a = swing sin(pi t)``,

with the exact derivative written out. The arm starts at :data:`UR5_Q0`, 0.1 rad off in every
joint, so the controllers have an error to correct. The UR5's tool rotation at the target has
a negative scalar part (``qw = -0.028``): a file of these samples with ``qw >= 0`` rows is the
case where the reference sign must be taken from the robot's start pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dqlqr import dualquat as dq
from dqlqr.trajectory import FunctionTrajectory

UR5_TARGET = (0.0, -1.2, 1.6, -1.9, -1.57, 0.3)
UR5_Q0 = tuple(
    float(q + d) for q, d in zip(UR5_TARGET, (0.1, -0.1, 0.1, 0.1, -0.1, 0.1), strict=True)
)
UR5_HORIZON = 1.0


def wobble(
    r0: np.ndarray, p0: np.ndarray, radius: float = 0.1, swing: float = 0.3
) -> FunctionTrajectory:
    """The analytic motion of the module docstring, starting at the pose ``(r0, p0)``."""
    n = np.ones(3) / np.sqrt(3.0)
    w = np.pi

    def parts(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = swing * np.sin(w * t)
        da = swing * w * np.cos(w * t)
        c, s = np.cos(a / 2)[..., None], np.sin(a / 2)[..., None]
        r = dq.qmul(r0, np.concatenate([c, s * n], -1))
        dr = dq.qmul(r0, 0.5 * da[..., None] * np.concatenate([-s, c * n], -1))
        z = np.zeros_like(t)
        p = np.stack([z, p0[0] + radius * (np.cos(w * t) - 1), p0[1] + radius * np.sin(w * t),
                      p0[2] + z], -1)  # fmt: skip
        dp = np.stack([z, -radius * w * np.sin(w * t), radius * w * np.cos(w * t), z], -1)
        h = np.concatenate([r, 0.5 * dq.qmul(p, r)], -1)
        dh = np.concatenate([dr, 0.5 * (dq.qmul(dp, r) + dq.qmul(p, dr))], -1)
        return h, dh

    return FunctionTrajectory(lambda t: parts(t)[0], lambda t: parts(t)[1], name="wobble")


def ur5_motion() -> FunctionTrajectory:
    """:func:`wobble` from the UR5's tool pose at :data:`UR5_TARGET`."""
    import dqlqr

    h = dqlqr.load_robot("ur5").pose(np.array(UR5_TARGET))
    return wobble(h[:4], dq.translation(h))


def samples(
    trajectory: FunctionTrajectory,
    horizon: float,
    step: float = 0.001,
    flip_seed: int | None = None,
) -> dict[str, np.ndarray]:
    """Columns ``t, x, y, z, qw, qx, qy, qz`` of the motion on ``t_k = k step``.

    With ``flip_seed``, a random half of the rows get the opposite quaternion sign; rows with
    ``qw < 0`` are flipped first, so without it every row has ``qw >= 0`` (as many tools write).
    """
    t = np.arange(round(horizon / step) + 1) * step
    h, _ = trajectory.sample(t)
    q = h[:, :4] * np.where(h[:, :1] < 0, -1.0, 1.0)
    if flip_seed is not None:
        rng = np.random.default_rng(flip_seed)
        q = q * np.where(rng.random(t.size) < 0.5, -1.0, 1.0)[:, None]
    p = dq.translation(h)
    cols = {"t": t, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}
    cols.update({k: q[:, i] for i, k in enumerate(("qw", "qx", "qy", "qz"))})
    return cols


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> Path:
    """Write the columns as a reference CSV (header ``t,x,y,z,qw,qx,qy,qz``, 17 digits)."""
    table = np.stack([cols[k] for k in ("t", "x", "y", "z", "qw", "qx", "qy", "qz")], 1)
    np.savetxt(path, table, delimiter=",", header="t,x,y,z,qw,qx,qy,qz", comments="", fmt="%.17g")
    return path


def write_npz(path: Path, cols: dict[str, np.ndarray]) -> Path:
    """Write the columns as a reference ``.npz`` (one 1-d array per column)."""
    with open(path, "wb") as f:
        np.savez(f, **cols)
    return path


def ur5_scenario(folder: Path, reference: str, extra: str = "") -> Path:
    """A UR5 scenario file in ``folder`` driven by the reference file ``reference``."""
    q0 = ", ".join(repr(q) for q in UR5_Q0)
    kind = "npz" if reference.endswith(".npz") else "csv"
    text = (
        f'[robot]\nname = "ur5"\nq0 = [{q0}]\n'
        f"[time]\nhorizon = {UR5_HORIZON}\nstep = 0.001\n"
        f'[trajectory]\nkind = "{kind}"\npath = "{reference}"\n{extra}'
        "[weights]\nq = 1.0\nr = 0.001\n"
    )
    path = folder / "ur5.toml"
    path.write_text(text)
    return path


def with_row_defect(cols: dict[str, np.ndarray], edit: str) -> dict[str, np.ndarray]:
    """A copy of the columns with one of the defects a reference file gets refused for:
    ``"nonincreasing"`` (row 5 repeats row 4's t), ``"short"`` (3 rows), ``"nonunit"`` (row 9's
    quaternion off unit norm by about 1e-2, beyond what rounding does); any other ``edit`` leaves
    them as they are."""
    cols = {k: v.copy() for k, v in cols.items()}
    if edit == "nonincreasing":
        cols["t"][5] = cols["t"][4]
    elif edit == "short":
        cols = {k: v[:3] for k, v in cols.items()}
    elif edit == "nonunit":
        cols["qw"][9] += 0.1
    return cols
