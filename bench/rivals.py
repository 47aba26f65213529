"""Cost per control step of every registered controller, side by side, on one scenario.

    python bench/rivals.py [--scenario panda_sine] [--t-end 2.0] [--repeats 3]

Each registered controller kind runs the scenario's closed loop in the Python engine
(``sim.engine = "python"``: the controller is called back from the one loop every period) from its
compare preset (``blf``: the scenario's own controller; a kind without a preset: its defaults),
``--repeats`` times, interleaved, in one process. It prints the median wall time per control step
of the whole closed loop (us/step: physics, recording, metrics and the controller), that minus the
``pd`` loop's (the controller's own cost beyond the cheapest law), and both as a ratio to ``ctc``.
Timing only: no test depends on it.
"""

from __future__ import annotations

import argparse
import statistics

from blf_mujoco import compare, controllers, presets, runner
from blf_mujoco.build import build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="panda_sine")
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    kinds = controllers.controller_kinds()
    names = {k: ("scenario" if k == "blf" else k) for k in kinds}
    assert all(v in presets.preset_names() or v in kinds for v in names.values())
    scn = compare.load(args.scenario, [f"sim.t_end={args.t_end}", f"metrics.settle_time={args.t_end / 2}",
                                       "sim.engine=python"])
    entries = {e.name: e for e in compare.entries(scn, list(names.values()))}
    times: dict[str, list[float]] = {k: [] for k in kinds}
    status: dict[str, str] = {}
    for _ in range(args.repeats):
        for k in kinds:
            setup = build(entries[names[k]].res)
            m = runner.execute(setup, None).metrics
            times[k].append(1e6 * m["wall_time_s"] / m["steps"])
            status[k] = m["status"]
    med = {k: statistics.median(v) for k, v in times.items()}
    base = med["pd"]
    print(f"{args.scenario}, {args.t_end:g} s, median of {args.repeats}, Python engine\n")
    print("| controller | preset | status | closed loop (us/step) | / ctc | controller beyond pd (us/step) | / ctc |")
    print("|---|---|---|---|---|---|---|")
    for k in kinds:
        own = med[k] - base
        ctc_own = med["ctc"] - base
        print(f"| `{k}` | `{names[k]}` | {status[k]} | {med[k]:.0f} | {med[k] / med['ctc']:.2f} | {own:.0f} | "
              f"{own / ctc_own:.1f} |" if ctc_own > 0 else "")


if __name__ == "__main__":
    main()
