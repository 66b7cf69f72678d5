"""The mujoco plant's speed against the dynamic plant's (issue 23), and their agreement.

Run: ``python benchmarks/bench_mujoco.py [--repeats 5]``

One 3 s UR5 run at a 0.1 ms plant step (30,000 plant steps; 3,000 control steps of 1 ms),
LQR r = 0.001 on the plant study's reference (``study_plant.py``), through
``dqlqr.simulate(..., plant=...)`` on ``DynamicPlant()`` and on ``MujocoPlant()`` (collision
meshes on, no obstacle), in one process, the two taking turns (the same machine load on both;
BLAS pinned to one thread). Target: the mujoco run in at most 1.5x the dynamic run's time
(the ratio of the medians). Also timed: the mujoco run with its contacts off, and the plants
alone (``start`` + 3,000 ``apply`` of the recorded commands, no controller).

Printed with the timings: the two runs' Err., Vel. and RMS torque, which must agree (1%, 2%).
"""

from __future__ import annotations

import argparse

import numpy as np

import dqlqr
from common import interleaved, machine, med, pin_blas
from dqlqr.loop.mujoco import MujocoPlant
from dqlqr.loop.plant import DynamicPlant
from study_plant import Q_TARGET, WEIGHTS, placed_reference, start

HORIZON, STEP, PLANT_STEP = 3.0, 1e-3, 1e-4


def rms_torque(trace: dqlqr.Trace) -> float:
    tau = trace.records["tau"][:-1]
    return float(np.sqrt(np.mean(np.sum(tau * tau, axis=1))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(machine())
    import mujoco

    print(f"mujoco {mujoco.__version__}")
    robot = dqlqr.load_robot("ur5")
    traj = placed_reference(robot, Q_TARGET["ur5"])
    q0 = start("ur5")
    schedule = dqlqr.plan(traj, dqlqr.Weights(**WEIGHTS), horizon=HORIZON, step=STEP)
    ctrl = dqlqr.LQRController(schedule)
    plants = {
        "dynamic": lambda: DynamicPlant(step=PLANT_STEP),
        "mujoco": lambda: MujocoPlant(step=PLANT_STEP),
        "mujoco, contacts off": lambda: MujocoPlant(step=PLANT_STEP, contacts=False),
    }
    traces: dict[str, dqlqr.Trace] = {}

    def loop(name: str):
        def fn() -> None:
            plant = plants[name]()
            traces[name] = dqlqr.simulate(robot, q0, traj, ctrl, HORIZON, STEP, plant=plant)

        return fn

    with pin_blas():
        times = interleaved({name: loop(name) for name in plants}, args.repeats)
        t_dyn, t_muj = med(times["dynamic"]), med(times["mujoco"])
        ratio = t_muj / t_dyn
        print(f"1. one 3 s UR5 run, 30,000 plant steps, {args.repeats} turns each (medians):")
        for name in plants:
            print(f"   {name:22s} {med(times[name]):.3f} s (fastest {min(times[name]):.3f} s)")
        print(f"   mujoco / dynamic = {ratio:.2f}x (target <= 1.5x) "
              f"{'PASS' if ratio <= 1.5 else 'FAIL'}")  # fmt: skip

        commands = traces["dynamic"].qdot[:-1]

        def alone(name: str):
            def fn() -> None:
                plant = plants[name]()
                plant.start(robot, q0[None], STEP, len(commands))
                for c in commands:
                    plant.measured()
                    plant.apply(c[None], STEP)
                plant.records()

            return fn

        times = interleaved({name: alone(name) for name in plants}, args.repeats)
        print("2. the plants alone (3,000 apply of the recorded commands):")
        for name in plants:
            print(f"   {name:22s} {med(times[name]):.3f} s "
                  f"({med(times[name]) / 30_000 * 1e6:.1f} us a plant step)")  # fmt: skip
    dyn, muj = traces["dynamic"], traces["mujoco"]
    print("3. agreement (mujoco against dynamic):")
    for key in ("error", "velocity"):
        a, b = dyn.meta["metrics"][key], muj.meta["metrics"][key]
        print(f"   {key:9s} {b:.9f} vs {a:.9f} ({abs(b / a - 1):.1e} relative; target 1e-2)")
    a, b = rms_torque(dyn), rms_torque(muj)
    print(f"   RMS tau   {b:.6f} vs {a:.6f} N m ({abs(b / a - 1):.1e} relative; target 2e-2)")
    print(f"   contacts  {muj.meta['plant']['contacts']}")


if __name__ == "__main__":
    main()
