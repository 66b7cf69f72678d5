"""The dynamic plant's speed and its integrator's accuracy (issue 14).

Run: ``python benchmarks/bench_plant.py [--repeats 3]``

Speed (BLAS pinned to one thread, medians over ``repeats``):

1. One 3 s UR5 run at a 0.1 ms plant step (30,000 dynamic steps; 3,000 control steps of
   1 ms), LQR r = 0.001 on the study's reference (``study_plant.py``), through
   ``dqlqr.simulate(..., plant=DynamicPlant())``. Target: at most 1 s.
2. A batch of 64 such runs, against one run. Target: at most 20x one run's time. Measured
   twice: the plant alone (``start`` + 3,000 ``apply`` of a recorded command, ``m = 64``
   against ``m = 1``), and the closed loop ``dqlqr.simulate_many(..., plant=...)``.

Accuracy of the integrator (semi-implicit Euler on ``pin.aba``), against independent answers:

3. Free fall from rest with zero torque, 1 s: the joint positions against SciPy's DOP853
   (rtol 1e-11) on ``pin.aba``, and the energy drift (Pinocchio's kinetic + potential).
4. The closed loop: the Err. of run 1 at plant steps 0.1 ms and 0.05 ms against 0.01 ms.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

import dqlqr
from common import machine, pin_blas, wall_times
from dqlqr.loop.plant import DynamicPlant
from study_plant import Q_TARGET, WEIGHTS, placed_reference, start

HORIZON, STEP = 3.0, 1e-3


def median_time(fn, repeats: int) -> float:
    """The median wall time of ``fn()`` over ``repeats`` (after one warm-up); the minimum too
    goes to ``FASTEST`` (on a shared machine the median moves with the load, the minimum less)."""
    times = wall_times(fn, repeats)
    FASTEST.append(min(times))
    return float(np.median(times))


FASTEST: list[float] = []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine())
    robot = dqlqr.load_robot("ur5")
    traj = placed_reference(robot, Q_TARGET["ur5"])
    q0 = start("ur5")
    schedule = dqlqr.plan(traj, dqlqr.Weights(**WEIGHTS), horizon=HORIZON, step=STEP)
    ctrl = dqlqr.LQRController(schedule)

    def one(plant_step: float = 1e-4) -> dqlqr.Trace:
        plant = DynamicPlant(step=plant_step)
        return dqlqr.simulate(robot, q0, traj, ctrl, HORIZON, STEP, plant=plant)

    with pin_blas():
        t_kin = median_time(lambda: dqlqr.simulate(robot, q0, traj, ctrl, HORIZON, STEP), 1)
        t_one = median_time(one, args.repeats)
        verdict = "PASS" if t_one <= 1.0 else "FAIL"
        print(f"1. one 3 s UR5 run, 30,000 plant steps: {t_one:.3f} s (fastest {FASTEST[-1]:.3f}; "
              f"target <= 1 s) {verdict}; the kinematic run: {t_kin:.3f} s")  # fmt: skip

        commands = one().qdot[:-1]

        def plant_alone(m: int) -> None:
            plant = DynamicPlant()
            plant.start(robot, np.tile(q0, (m, 1)), STEP, len(commands))
            for c in commands:
                plant.measured()
                plant.apply(np.tile(c, (m, 1)), STEP)
            plant.records()

        p1 = median_time(lambda: plant_alone(1), args.repeats)
        p64 = median_time(lambda: plant_alone(64), args.repeats)
        print(f"2a. the plant alone: m = 1 {p1:.3f} s, m = 64 {p64:.3f} s, ratio {p64 / p1:.1f}x "
              f"(target <= 20x) {'PASS' if p64 / p1 <= 20 else 'FAIL'}")  # fmt: skip
        t64 = median_time(
            lambda: dqlqr.simulate_many(
                robot, q0, traj, [ctrl] * 64, HORIZON, STEP, plant=DynamicPlant()
            ),
            1,
        )
        print(f"2b. the closed loop, simulate_many of 64: {t64:.2f} s, ratio {t64 / t_one:.1f}x "
              f"(target <= 20x) {'PASS' if t64 / t_one <= 20 else 'FAIL'}")  # fmt: skip

    model, data = robot.model, robot.model.createData()
    qf = np.array(Q_TARGET["ur5"])

    def energy(q: np.ndarray, v: np.ndarray) -> float:
        kinetic = pin.computeKineticEnergy(model, data, q, v)
        return float(kinetic + pin.computePotentialEnergy(model, data, q))

    sol = solve_ivp(
        lambda t, x: np.concatenate([x[6:], pin.aba(model, data, x[:6], x[6:], np.zeros(6))]),
        (0.0, 1.0),
        np.concatenate([qf, np.zeros(6)]),
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
    )
    for dt in (1e-4, 5e-5):
        plant = DynamicPlant(step=dt, torque_limits=False)
        plant.start(robot, qf[None], 0.01, 100)
        drift, peak = 0.0, 0.0
        for _ in range(100):
            plant.advance_with_torque(np.zeros(6), round(0.01 / dt))
            q, v = plant.true_state()
            drift = max(drift, abs(energy(q[0], v[0]) - energy(qf, np.zeros(6))))
            peak = max(peak, pin.computeKineticEnergy(model, data, q[0], v[0]))
        err = np.max(np.abs(q[0] - sol.y[:6, -1]))
        print(f"3. free fall 1 s at dt = {dt:g} s: max |q - q_DOP853| = {err:.2e} rad after "
              f"{np.max(np.abs(q[0] - qf)):.2f} rad of motion; energy drift {drift:.3f} J "
              f"= {drift / peak:.1e} of the peak kinetic energy {peak:.1f} J")  # fmt: skip
    with pin_blas():
        ref = one(1e-5).meta["metrics"]["error"]
        for dt in (1e-4, 5e-5):
            err = one(dt).meta["metrics"]["error"]
            print(f"4. closed loop at plant step {dt:g} s: Err. {err:.6f} vs {ref:.6f} at 1e-5 s "
                  f"({abs(err / ref - 1):.1e} relative)")  # fmt: skip


if __name__ == "__main__":
    main()
