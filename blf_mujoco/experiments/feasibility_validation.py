"""Does ``blf-mujoco check``'s verdict predict what the closed loop does? A confusion matrix per
shipped scenario.

    python -m blf_mujoco.experiments.feasibility_validation [--draws N] [--t-end S] [--workers N]
        [--out DIR] [--docs docs/feasibility.md] [--scenarios a,b]

For each shipped scenario (scenarios/*.toml, BLF controller) and each seed 0..N-1, the
initial state is drawn inside D by the scenario's own generator (``initial.random =
"around_reference"`` with spread_q = k1/2 and spread_qd = (k2 - lambda1 k1)/2 per joint, clipped to
D, so that abs(e1(0)) <= k1/2 and abs(e2(0)) <= k2/2: inside the barriers; uniform draws in the
whole box, ``"feasible"``, find no state inside the Panda's barriers in 10000 tries), ``check``
gives its verdict for that state, and the same
scenario runs for ``--t-end`` seconds through the batch machinery (:mod:`blf_mujoco.batch`, the
runs in ``--out``). A run *breaches* when it violates the q or q' box, or stops before its horizon
(a barrier breakdown, divergence, a failed run).

The verdict depends on the initial state only through V3(0) (docs/feasibility.md): where
V_bar = c/2 + eps^2/(4 lambda) >= V(0), rho, and so every condition, is the same for every draw, and
the check of the first such draw stands for the others (the same samples: the same seed); any other
draw is checked on its own.

``--docs FILE`` replaces the section between ``<!-- validation:begin -->`` and
``<!-- validation:end -->`` of FILE with the table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from blf_mujoco import batch, feasibility, outputs, scenario, shipped
from blf_mujoco.errors import ScenarioError
from blf_mujoco.feasibility.conditions import initial_V3

SCENARIOS = shipped.SCENARIOS_DIR
BEGIN, END = "<!-- validation:begin -->", "<!-- validation:end -->"
CHECK_SAMPLES = 300


def _lit(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.atleast_1d(v)) + "]"


def _v3(report) -> float:
    return report.V3_0 + report.nn_term_0


def _beta_term(report) -> float:
    return report.c_half + report.epsilon**2 / (4 * report.lam)


def _breach(result: dict) -> bool:
    m = result.get("metrics")
    if m is None:
        return True
    if m["status"] != "ok" or m.get("steps") != m.get("steps_planned"):
        return True
    return any(sum(v.get(k, []) or []) > 0 for v in (m["violations"],) for k in ("q", "qd"))


def validate(name: str, draws: int, t_end: float, out: Path, workers: int) -> dict:
    """The confusion matrix of one scenario: verdict (holds / not) x run (breach / not)."""
    path = SCENARIOS / f"{name}.toml"
    ctrl = scenario.resolve(scenario.load(path)).controller
    k1, k2 = (np.broadcast_to(np.asarray(getattr(ctrl, k), float), (len(np.atleast_1d(ctrl.lambda1)),))
              for k in ("k1", "k2"))
    l1 = np.asarray(ctrl.lambda1, float)
    # abs(e1(0)) <= k1/2 and abs(e2(0)) <= spread_qd + lambda1 spread_q = k2/2: inside the barriers
    sq, sqd = k1 / 2, np.maximum(k2 - l1 * k1, 0.0) / 2
    sets = ['initial.random="around_reference"', f"initial.spread_q={_lit(sq)}", f"initial.spread_qd={_lit(sqd)}",
            f"sim.t_end={t_end}", f"metrics.settle_time={min(t_end / 2, 0.5)}"]
    shared = None  # the report standing for every draw with V(0) <= c/2 + eps^2/(4 lambda)
    verdicts: dict[int, str] = {}
    checked = 0
    b = batch.Batch(out / name, "validation", name, str(path),
                    lambda p, r: {"seed": p.label["seed"], "breach": _breach(r), "status": r.get("status")})

    def points():
        nonlocal shared, checked
        for s in range(draws):
            try:
                scn = scenario.load(path, sets + [f"scenario.seed={s}"])
            except ScenarioError as exc:
                yield b.prepare(s, {"seed": s}, exc, str(path))
                continue
            if shared is not None:
                if initial_V3(scn) + shared.nn_term_0 <= _beta_term(shared):  # the same rho as shared
                    verdicts[s] = shared.verdict()
                    yield b.prepare(s, {"seed": s}, scn, str(path))
                    continue
            r = feasibility.check(scn, samples=CHECK_SAMPLES, seed=0)
            checked += 1
            if not r.applicable:
                raise SystemExit(f"{name}: check is not applicable ({r.reason})")
            if shared is None and _v3(r) <= _beta_term(r):
                shared = r
            verdicts[s] = r.verdict()
            yield b.prepare(s, {"seed": s}, scn, str(path))

    rows = []
    outputs.claim_folder(out / name, "validation", name, str(path))
    ex = batch.Executor("local", workers)
    try:
        b.run(points(), ex, rows.append)
    finally:
        ex.close()
    m = {"holds&no-breach": 0, "holds&breach": 0, "fails&no-breach": 0, "fails&breach": 0}
    kinds: dict[str, int] = {}
    for row in rows:
        v = verdicts[row["seed"]]
        kinds[v] = kinds.get(v, 0) + 1
        m[("holds" if v == "holds" else "fails") + ("&breach" if row["breach"] else "&no-breach")] += 1
    return {"scenario": name, "draws": len(rows), "matrix": m, "verdicts": kinds, "checked": checked}


def table(results: list[dict], draws: int, t_end: float, wall: float, workers: int, names: str | None = None) -> str:
    only = f" --scenarios {names}" if names else ""
    L = [BEGIN, "",
         f"Generated with `python -m blf_mujoco.experiments.feasibility_validation --draws {draws} --t-end {t_end:g} "
         f"--workers {workers}{only} --docs docs/feasibility.md` ({wall / 60:.1f} min on {workers} cores): {draws} initial "
         f"states per scenario drawn in D by the scenario's generator (`initial.random = \"around_reference\"`, "
         f"spread_q = k1/2, spread_qd = (k2 - lambda1 k1)/2, `scenario.seed` = 0..{draws - 1}), each run {t_end:g} s. "
         "*fails* is every verdict but holds "
         "(fails, undecided, vacuous: counts in the last column); a breach is a q or q' violation or a run "
         "that stops before its horizon.", "",
         "| scenario | holds & no breach | holds & breach | fails & no breach | fails & breach | verdicts |",
         "|---|---:|---:|---:|---:|---|"]
    for r in results:
        m = r["matrix"]
        v = ", ".join(f"{k} {n}" for k, n in sorted(r["verdicts"].items()))
        L.append(f"| {r['scenario']} | {m['holds&no-breach']} | {m['holds&breach']} | {m['fails&no-breach']} | "
                 f"{m['fails&breach']} | {v} |")
    tot = {k: sum(r["matrix"][k] for r in results) for k in results[0]["matrix"]} if results else {}
    if tot:
        L.append(f"| **all** | {tot['holds&no-breach']} | {tot['holds&breach']} | {tot['fails&no-breach']} | "
                 f"{tot['fails&breach']} | |")
    L += ["", END]
    return "\n".join(L)


def shipped() -> list[str]:
    out = []
    for p in sorted(SCENARIOS.glob("*.toml")):
        try:
            if scenario.resolve(scenario.load(p)).controller.kind == "blf":
                out.append(p.stem)
        except ScenarioError:
            continue
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--t-end", type=float, default=1.0, help="horizon of each run, s (default 1)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/feasibility_validation")
    ap.add_argument("--docs", help="the page whose validation section is replaced")
    ap.add_argument("--scenarios", help="comma-separated names (default: every shipped BLF scenario)")
    a = ap.parse_args(argv)
    names = a.scenarios.split(",") if a.scenarios else shipped()
    t0 = time.perf_counter()
    results = []
    for name in names:
        r = validate(name, a.draws, a.t_end, Path(a.out), a.workers)
        print(f"{name}: {r['matrix']} verdicts {r['verdicts']} ({r['checked']} checked in full)", flush=True)
        results.append(r)
    text = table(results, a.draws, a.t_end, time.perf_counter() - t0, a.workers, a.scenarios)
    print(text)
    if a.docs:
        page = Path(a.docs).read_text()
        if BEGIN in page and END in page:
            page = page[:page.index(BEGIN)] + text + page[page.index(END) + len(END):]
        else:
            page = page.rstrip() + "\n\n## Validation against the closed loop\n\n" + text + "\n"
        outputs.write_atomic(Path(a.docs), page)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
