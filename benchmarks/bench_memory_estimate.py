"""The memory estimate a run is refused with (``dqlqr.memory``) against the measured peak.

Each run is ``dqlqr simulate --horizon H --controller C --quiet`` in a fresh process; its peak
resident memory is ``ru_maxrss`` of that child. Prints, per run, the steps, the measured peak,
the estimate and their ratio (the estimate is meant to be above the peak, within 2.5x)::

    python benchmarks/bench_memory_estimate.py
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import dqlqr

RUNS = [(5.0, "lqr"), (60.0, "lqr"), (120.0, "lqr"), (5.0, "k"), (60.0, "k"), (120.0, "k")]


def peak_rss(horizon: float, controller: str) -> int:
    """Peak RSS (bytes) of one ``dqlqr simulate`` in a fresh child process."""
    exe = shutil.which("dqlqr")
    assert exe is not None, "pip install -e . first"
    script = (
        "import resource, subprocess; "
        f"subprocess.run([{exe!r}, 'simulate', '--horizon', '{horizon}', '--controller', "
        f"'{controller}', '--quiet'], check=True, stdout=subprocess.DEVNULL); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)"
    )
    return int(subprocess.check_output([sys.executable, "-c", script]))


def main() -> None:
    print(
        f"{'horizon':>8s} {'ctrl':>4s} {'steps':>7s} {'peak MiB':>9s} {'estimate MiB':>13s} ratio"
    )
    for horizon, controller in RUNS:
        scn = dqlqr.load_scenario("paper").with_overrides(horizon=horizon, controller=controller)
        peak = peak_rss(horizon, controller)
        estimate = scn.memory_needed()
        print(
            f"{horizon:8g} {controller:>4s} {scn.n_steps:7d} {peak / 2**20:9.1f} "
            f"{estimate / 2**20:13.1f} {estimate / peak:5.2f}"
        )


if __name__ == "__main__":
    main()
