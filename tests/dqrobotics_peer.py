"""DQ Robotics as a second implementation of the paper's kinematics and closed loops.

Its COMAU Smart Six is the modified DH table of ``shared/notes/reading-the-paper.md`` with the
tool ``Rx(pi) Rz(pi)`` as effector (:func:`check_peer_model` checks that its ``fkm`` is our
pose). The test suite checks Table I against it (``tests/test_paper.py``); the benchmarks time
it (``benchmarks/common.py`` imports it from here). DQ Robotics is in the ``test`` extra.

In the DQ Robotics 26.4 wheel ``1 - x`` returns ``x - 1`` for a DQ ``x``, so the code writes
``DQ([1.0]) - x``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dqlqr import paper

#: The paper's start configuration (rad).
THETA0 = np.array([0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0])
#: Our pose at THETA0, from the reading notes.
POSE_THETA0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, -0.5375, 0.0, 0.398535])
KEYS = ("error", "velocity", "acceleration")


def comau_dqrobotics() -> Any:
    """The COMAU Smart Six in DQ Robotics: modified DH table plus the tool ``Rx(pi) Rz(pi)``."""
    from dqrobotics import i_, k_
    from dqrobotics.robot_modeling import DQ_SerialManipulatorMDH

    pi = math.pi
    table = np.array(
        [
            [0.0, -pi / 2, pi / 2, 0.0, 0.0, 0.0],  # theta offset
            [-0.45, 0.0, 0.0, -0.64707, 0.0, -0.095],  # d
            [0.0, 0.150, 0.590, 0.13, 0.0, 0.0],  # a
            [pi, pi / 2, pi, -pi / 2, -pi / 2, pi / 2],  # alpha
            [0.0] * 6,  # joint types: all revolute
        ]
    )
    robot = DQ_SerialManipulatorMDH(table)
    rx = math.cos(pi / 2) + i_ * math.sin(pi / 2)
    rz = math.cos(pi / 2) + k_ * math.sin(pi / 2)
    robot.set_effector(rx * rz)
    return robot


def check_peer_model(peer: Any, robot: Any, samples: int = 50) -> None:
    """Raise unless the peer's fkm at theta0 is our documented pose and both models agree."""
    from dqrobotics import vec8

    h0 = vec8(peer.fkm(THETA0))
    if np.abs(h0 - POSE_THETA0).max() > 1e-12:
        raise AssertionError(f"DQ Robotics COMAU: fkm(theta0) = {h0}, expected {POSE_THETA0}")
    rng = np.random.default_rng(1)
    for _ in range(samples):
        q = rng.uniform(-math.pi, math.pi, 6)
        h, J = robot.pose_and_jacobian(q)
        if (
            np.abs(vec8(peer.fkm(q)) - h).max() > 1e-12
            or np.abs(peer.pose_jacobian(q) - J).max() > 1e-12
        ):
            raise AssertionError(f"DQ Robotics and dqlqr disagree at q = {q.tolist()}")


def peer_reference(t: float) -> tuple[Any, Any]:
    """The paper's reference ``h_d(t)`` and ``dh_d/dt`` as DQ objects, from its formulas.

    What a DQ Robotics user writes: ``r_d = cos(phi/2) + sin(phi/2) n``, ``h_d = r_d + eps
    (1/2) t_d r_d`` and the derivative by the product rule (as :class:`PaperTrajectory`).
    """
    from dqrobotics import DQ, E_, i_, j_, k_

    w = math.pi
    ct, st = math.cos(w * t), math.sin(w * t)
    a = 0.1
    td = (0.99707 + a * ct) * i_ + (0.1 + a * ct) * j_ + (1.075 + a * st) * k_
    dtd = (-a * w * st) * i_ + (-a * w * st) * j_ + (a * w * ct) * k_
    half = 0.5 * (0.25 * st + math.pi)
    dhalf = 0.5 * 0.25 * w * ct
    v = np.array([ct, st, st - 2.0])
    dv = w * np.array([-st, ct, ct])
    nv = float(np.linalg.norm(v))
    n_ = v / nv
    dn_ = (dv - n_ * float(n_ @ dv)) / nv
    n = n_[0] * i_ + n_[1] * j_ + n_[2] * k_
    dn = dn_[0] * i_ + dn_[1] * j_ + dn_[2] * k_
    r = DQ([math.cos(half)]) + math.sin(half) * n
    dr = DQ([-math.sin(half) * dhalf]) + (math.cos(half) * dhalf) * n + math.sin(half) * dn
    h_d = r + E_ * 0.5 * td * r
    dh_d = dr + E_ * 0.5 * (dtd * r + td * dr)
    return h_d, dh_d


def peer_rows(robot, step: float = paper.STEP) -> list[dict]:
    """Section IV's five runs on DQ Robotics' kinematics, and their Table I rows.

    The closed loops as a DQ Robotics user writes them: its COMAU (:func:`comau_dqrobotics`),
    the reference from DQ objects (:func:`peer_reference`), ``e = 1 - x* h_d``,
    ``N = H8-(h_d) C8 J``, ``qdot = pinv(N) (-u)`` by ``numpy.linalg.pinv``, forward Euler;
    the LQR runs play dqlqr's schedules (the planner is not what is checked). The rows are
    computed here from the recorded ``e`` and ``u`` with Table I's formulas (Err.
    ``tau sum_{k<N} ||e_k||``, Vel. ``tau sum_{k<N} ||u_k||``, Acc.
    ``tau sum_{0<k<N} | ||u_k|| - ||u_{k-1}|| |``), not with :func:`dqlqr.metrics.metrics`.
    """
    from dqrobotics import C8, DQ, conj, haminus8, vec8

    peer = comau_dqrobotics()
    check_peer_model(peer, robot)
    controllers = paper.controllers_for(paper.CASES, step=step)
    n = round(paper.HORIZON / step)
    refs = [peer_reference(i * step) for i in range(n)]
    one, c8 = DQ([1.0]), C8()
    rows = []
    for case, ctrl in zip(paper.CASES, controllers, strict=True):
        theta = np.array(THETA0, dtype=float)
        es, us = [], []
        for i, (hd, dhd) in enumerate(refs):
            x = peer.fkm(theta)
            e = vec8(one - conj(x) * hd)
            if case.controller == "lqr":
                s = ctrl.schedule
                u = -(s.Rinv[i] @ (s.P[i] @ e + s.xi[i]))
            elif case.controller == "k":
                u = -case.gain * e
            else:
                u = -(case.gain * e - vec8(conj(hd) * dhd))
            N = haminus8(hd) @ c8 @ peer.pose_jacobian(theta)
            qdot = np.linalg.pinv(N) @ (-u)
            es.append(e)
            us.append(u)
            theta = theta + step * qdot
        e_norm = np.linalg.norm(es, axis=1)
        u_norm = np.linalg.norm(us, axis=1)
        vals = {
            "error": step * e_norm.sum(),
            "velocity": step * u_norm.sum(),
            "acceleration": step * np.abs(np.diff(u_norm)).sum(),
        }
        pub = paper.TABLE_I[(case.controller, case.gain)]
        rows.append(
            {
                "label": case.label,
                **vals,
                "relative_difference": {k: vals[k] / pub[k] - 1 for k in KEYS},
            }
        )
    return rows
