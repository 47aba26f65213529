"""Peak memory of a run against its horizon: a long run streams its series to disk, so its peak
resident memory should not grow with t_end.

    python bench/memory.py [--short 10000] [--long 10000000] [--record-every 10]

Each run is ``blf-mujoco run paper_one_link_corrected`` with t_end = steps x 1 ms, writing its run
folder (time series streamed to disk, plots from the bounded preview), in a fresh process whose
peak resident set size (VmHWM, Linux) is read when the run has finished. The two runs are made
one after the other with the same settings, and the ratio long / short is printed (the target is
<= 1.5).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CHILD = r"""
import json, sys, time
from pathlib import Path
from blf_mujoco import runner, scenario
steps, every, out = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
scn = scenario.load("paper_one_link_corrected", [f"sim.t_end={steps * 0.001}", f"metrics.settle_time={min(2.0, steps * 0.0005)}",
                                                 f"output.record_every={every}"])
t = time.perf_counter()
res, r = runner.run_scenario(scn, out)
wall = time.perf_counter() - t
hwm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM"))
print(json.dumps({"steps": r.metrics["steps"], "status": r.status, "rows": r.metrics["rows_recorded"],
                  "peak_rss_mb": hwm / 1024, "wall_s": wall,
                  "npz_mb": (out / "timeseries.npz").stat().st_size / 2**20}))
"""


def measure(steps: int, every: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", _CHILD, str(steps), str(every), str(Path(tmp) / "run")],
                             check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", type=int, default=10_000, help="control steps of the short run")
    ap.add_argument("--long", type=int, default=10_000_000, help="control steps of the long run")
    ap.add_argument("--record-every", type=int, default=10, help="output.record_every of both runs")
    args = ap.parse_args()
    measure(1000, 1)  # compile and cache the kernels first, outside both measurements
    t0 = time.time()
    rows = [measure(args.short, args.record_every), measure(args.long, args.record_every)]
    print(f"paper_one_link_corrected at 1 kHz, output.record_every = {args.record_every}, run folder written "
          f"(series streamed to disk); each run in a fresh process ({time.time() - t0:.0f} s in all)")
    print(f"{'steps':>10s} {'rows kept':>10s} {'status':>8s} {'wall (s)':>9s} {'npz (MB)':>9s} {'peak RSS (MB)':>14s}")
    for r in rows:
        print(f"{r['steps']:10d} {r['rows']:10d} {r['status']:>8s} {r['wall_s']:9.1f} {r['npz_mb']:9.1f} "
              f"{r['peak_rss_mb']:14.1f}")
    print(f"peak RSS ratio long / short: {rows[1]['peak_rss_mb'] / rows[0]['peak_rss_mb']:.3f} (target <= 1.5)")


if __name__ == "__main__":
    main()
