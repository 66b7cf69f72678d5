"""The receding-horizon trade-off: Err. and Vel. against the window W, on two references.

Run: ``python scripts/receding_tradeoff.py [--replan 0.01]
[--plot docs/_static/receding_tradeoff.png]``

For the paper's scenario (COMAU, 3 s) and the UR5 figure-eight (``examples/ur5_eight``, 4 s),
each at 1 ms: the full-horizon DQ-LQR run, then ``[controller] window = W`` for W in
{0.1, 0.25, 0.5, 1.0} s, replanned every ``--replan`` s. Prints one JSON object (the rows) and
draws Err. and Vel. relative to the full-horizon run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import dqlqr  # noqa: E402

WINDOWS = (0.1, 0.25, 0.5, 1.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replan", type=float, default=0.01)
    parser.add_argument("--plot", type=Path, default=None)
    args = parser.parse_args()
    scenarios = {
        "paper (COMAU)": dqlqr.load_scenario("paper"),
        "UR5 figure-eight": dqlqr.load_scenario(ROOT / "examples" / "ur5_eight" / "eight.toml"),
    }
    rows = []
    for name, scn in scenarios.items():
        full = scn.simulate().meta["metrics"]
        rows.append({"reference": name, "window": None, "error": full["error"],
                     "velocity": full["velocity"], "seconds": None})  # fmt: skip
        for w in WINDOWS:
            s = dataclasses.replace(scn, window=w, replan=args.replan)
            t0 = time.perf_counter()
            m = s.simulate().meta["metrics"]
            rows.append({
                "reference": name, "window": w, "error": m["error"], "velocity": m["velocity"],
                "error_vs_full": m["error"] / full["error"] - 1,
                "velocity_vs_full": m["velocity"] / full["velocity"] - 1,
                "seconds": time.perf_counter() - t0,
            })  # fmt: skip
            print(json.dumps(rows[-1]), file=sys.stderr)
    print(json.dumps({"replan": args.replan, "rows": rows}, indent=2))
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
        for name in scenarios:
            mine = [r for r in rows if r["reference"] == name and r["window"] is not None]
            ws = [r["window"] for r in mine]
            axes[0].plot(ws, [100 * r["error_vs_full"] for r in mine], "o-", label=name)
            axes[1].plot(ws, [100 * r["velocity_vs_full"] for r in mine], "o-", label=name)
        for ax, what in zip(axes, ("Err.", "Vel."), strict=True):
            ax.axhline(0.0, color="0.6", lw=0.8)
            ax.set_xscale("log")
            ax.set_xticks(WINDOWS, [f"{w:g}" for w in WINDOWS])
            ax.set_xlabel("window W (s)")
            ax.set_ylabel(f"{what} vs full-horizon LQR (%)")
            ax.grid(alpha=0.3)
        axes[0].legend()
        fig.suptitle(f"Receding-horizon DQ-LQR, replanned every {args.replan:g} s, 1 ms")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
