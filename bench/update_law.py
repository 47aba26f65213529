"""Cost per control step of the learning-update ablations on panda_sine, side by side.

    python bench/update_law.py [--repeats 3] [--t-end 2.0]

Runs ``panda_sine`` for ``--t-end`` seconds with the presets blf_lwnn (the paper's update (29)),
blf_composite (Slotine-Li composite adaptation), blf_sigma, blf_emod (leakage) and
blf_composite_learning (Pan-Yu composite learning, Python engine only), all in the Python engine so
that they compare alike (and blf_lwnn compiled for scale), interleaved and repeated; prints the
median wall time per control step and the NN's share of it (metrics ``nn_time_share``).
"""

from __future__ import annotations

import argparse
import statistics

from blf_mujoco import compare, runner, scenario

PRESETS = ["blf_lwnn", "blf_composite", "blf_sigma", "blf_emod", "blf_composite_learning"]


def main(repeats: int, t_end: float) -> None:
    cases = [(p, "python") for p in PRESETS] + [("blf_lwnn", "compiled")]
    times = {c: [] for c in cases}
    share = {c: [] for c in cases}
    for _ in range(repeats):
        for name, engine in cases:
            scn = scenario.load("panda_sine", [f"sim.t_end={t_end!r}", f"metrics.settle_time={t_end / 2!r}",
                                               f'sim.engine="{engine}"'])
            e, = compare.entries(scn, [name])
            m = runner.run_scenario(e.scn, None)[1].metrics
            times[(name, engine)].append(m["wall_time_s"] / m["steps"])
            share[(name, engine)].append(m["nn_time_share"])
    print(f"panda_sine, {t_end:g} s, median of {repeats}")
    print("| preset | engine | us per step | NN share |")
    print("|---|---|---|---|")
    for c in cases:
        print(f"| {c[0]} | {c[1]} | {1e6 * statistics.median(times[c]):.1f} | {statistics.median(share[c]):.2f} |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=2.0)
    a = ap.parse_args()
    main(a.repeats, a.t_end)
