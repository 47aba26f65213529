"""The trial that picks the leakage presets' sigma (``blf_sigma``, ``blf_emod``; docs/compare.md).

    python -m blf_mujoco.experiments.leakage [--periods P]

Runs ``two_link_sine`` for P periods (default 2) with the scenario's LWNN and each sigma of
:data:`SIGMAS` under sigma- and e-modification (approximators/leakage.py), and prints one Markdown
table: status, the last period's worst-joint rms e1 and rms(f_u - f_hat) / rms(f_u), and the fraction of theta at
its projection bound c_theta.
The presets take, per kind, the sigma with the lowest last-period rms e1 among the runs that end ok
(:func:`pick`); the table and the pick are pasted into docs/compare.md with this command.
"""

from __future__ import annotations

import argparse

from blf_mujoco import runner, scenario

ARM = "two_link_sine"
SIGMAS = {"sigma": [0.001, 0.01, 0.1, 1.0], "e": [0.01, 0.1, 1.0, 10.0]}


def trial(periods: int) -> list[dict]:
    P = runner.build(scenario.resolve(scenario.load(ARM))).reference.period()
    rows = []
    for kind, sigmas in SIGMAS.items():
        for s in [None, *sigmas] if kind == "sigma" else sigmas:
            leak = [] if s is None else [f'controller.approximator.leakage={{kind="{kind}", sigma={s!r}}}']
            scn = scenario.load(ARM, [f"sim.t_end={periods * P!r}", f"metrics.settle_time={P!r}", *leak])
            _, r = runner.run_scenario(scn, None)
            m = r.metrics
            rows.append({"kind": "none" if s is None else kind, "sigma": s, "status": m["status"],
                         "e1": max(m["rms_e1_by_period"][-1]), "f_u": m["f_u_tilde_ratio_by_period"][-1],
                         "bound": m["theta_at_bound_fraction"]})
    return rows


def pick(rows: list[dict], kind: str) -> float:
    ok = [r for r in rows if r["kind"] == kind and r["status"] == "ok"]
    return min(ok, key=lambda r: r["e1"])["sigma"]


def _sig(s) -> str:
    return "" if s is None else f"{s:g}"


def table(rows: list[dict]) -> str:
    L = ["| leakage | sigma | status | rms e1, last period, worst joint (rad) | f_u ratio, last period | theta at bound |",
         "|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['kind']} | {_sig(r['sigma'])} | "
                 f"{r['status']} | {r['e1']:.3g} | {r['f_u']:.3g} | {r['bound']:.3g} |")
    return "\n".join(L)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=2)
    a = ap.parse_args()
    rows = trial(a.periods)
    print(table(rows))
    print(f"\npick: sigma-modification sigma = {pick(rows, 'sigma'):g}, e-modification sigma = {pick(rows, 'e'):g}")
