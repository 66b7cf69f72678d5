"""Target 5 of issue 6: ``dqlqr --help`` starts in under twice ``python -c "import numpy"``.

Run: ``python benchmarks/bench_startup.py [--runs 21]``

Both commands run as fresh subprocesses, taking turns, ``runs`` times each (hyperfine-like);
the figure is the median wall time. Also checked: the help imports none of Pinocchio,
meshcat, matplotlib, scipy (the modules ``dqlqr --help`` must not load). Target: ratio < 2.0.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time

from common import machine, row, verdict

HEAVY = ("pinocchio", "meshcat", "matplotlib", "scipy")


def wall(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=21)
    args = parser.parse_args()
    exe = shutil.which("dqlqr")
    if exe is None:
        raise SystemExit("dqlqr is not on PATH: pip install -e . first")
    help_cmd = [exe, "--help"]
    numpy_cmd = [sys.executable, "-c", "import numpy"]
    for cmd in (help_cmd, numpy_cmd):
        wall(cmd)  # warm the file cache
    t_help, t_numpy = [], []
    for _ in range(args.runs):
        t_help.append(wall(help_cmd))
        t_numpy.append(wall(numpy_cmd))
    probe = (
        "import sys, runpy; sys.argv = ['dqlqr', '--help']\n"
        "try:\n    runpy.run_module('dqlqr_cli.app', run_name='__main__')\n"
        "except SystemExit:\n    pass\n"
        f"print('HEAVY:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True
    ).stdout
    loaded = [ln.removeprefix("HEAVY:") for ln in out.splitlines() if ln.startswith("HEAVY:")]
    ratio = statistics.median(t_help) / statistics.median(t_numpy)
    print(machine())
    print(f"{args.runs} runs each, taking turns")
    print(row("dqlqr --help", statistics.median(t_help) * 1e3, "ms"))
    print(row('python -c "import numpy"', statistics.median(t_numpy) * 1e3, "ms"))
    print(f"heavy modules imported by --help: {(loaded[0] if loaded else '?') or 'none'}")
    print(verdict(ratio, 2.0, "target 5, dqlqr --help vs import numpy"))


if __name__ == "__main__":
    main()
