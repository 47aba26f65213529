"""Sweep throughput on 1 and 2 local workers, side by side in one run.

    python bench/sweep_throughput.py [--runs 100] [--repeats 2]

Runs the same sweep (the paper's one-link scenario as published, full 10 pi s horizon, initial
states drawn in D inside the barriers: ``initial.random = "feasible"``) into fresh folders with
``--workers 1`` and ``--workers 2``, alternating, and prints runs per second for each and their ratio
(the target: 2 workers give at least 1.8 times the throughput of 1). The time includes starting
the worker processes; the compiled kernels come from numba's on-disk cache.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from blf_mujoco import sweep

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spec = tmp / "throughput.toml"
        spec.write_text(
            f'[sweep]\nname = "throughput"\nbase = "{ROOT / "scenarios" / "paper_one_link.toml"}"\n'
            f'mode = "random"\nsamples = {args.runs}\nseed = 1\nplots = false\n'
            "set = ['initial.random=\"feasible\"', 'output.plots=false']\n"
            '[sweep.random]\n"scenario.seed" = {integers = [0, 1000000000]}\n')
        # Warm the numba cache and the imports once.
        sweep.run_sweep(spec, tmp / "warm", workers=1, progress=False)
        rates = {1: [], 2: []}
        for rep in range(args.repeats):
            for workers in (1, 2):
                t = time.perf_counter()
                s = sweep.run_sweep(spec, tmp / f"w{workers}_{rep}", workers=workers, progress=False)
                wall = time.perf_counter() - t
                assert s["runs"] == args.runs and s["resumed"] == 0
                rates[workers].append(args.runs / wall)
    r1, r2 = statistics.median(rates[1]), statistics.median(rates[2])
    print(f"{args.runs} runs of paper_one_link (31.4 s simulated each), median of {args.repeats}")
    print(f"1 worker : {r1:6.2f} runs/s")
    print(f"2 workers: {r2:6.2f} runs/s")
    print(f"ratio    : {r2 / r1:6.2f}  (target >= 1.8)")


if __name__ == "__main__":
    main()
