"""Cost per control step of the closed loop against a bare MuJoCo step, side by side.

    python bench/closed_loop.py [--repeats 5] [--steps 20000]

For each arm (the one-link arm, the two-link arm, Panda) and in one process, interleaved and
repeated, it times:

  bare, Python loop     ``mujoco.mj_step(m, d)`` in a Python for-loop, constant ctrl
  bare, compiled loop   the same mj_step called from a numba loop (MuJoCo's own cost)
  closed loop, compiled the one loop (blf_mujoco/loop.py) with the BLF law + NN compiled in it:
                        observe, control, actuate, score, step, record, check, and the recording
                        of each block (online metrics, the kept rows)
  closed loop, Python   the same loop with the controller called back into Python each step
                        (sim.engine = "python": the way every other controller runs)

and the NN's share of the compiled loop's time (``nn_time_share`` of the run's metrics: the NN's
evaluate and update are timed inside the compiled loop with the monotonic clock).

and prints the median microseconds per control step, the ratio closed/bare (the target is
<= 1.5 for Panda at 1 kHz with the online NN, against the Python-loop mj_step a user would write)
and the real-time factor. Control and physics run at 1 kHz in all three (the kHz column).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import mujoco
from numba import njit

from blf_mujoco import kernels, runner, scenario

ROOT = Path(__file__).resolve().parent.parent
ARMS = [
    ("one_link", "paper_one_link_corrected", []),
    # The same arm and reference as two_link_sine, at 1 kHz with the online NN like the others.
    ("two_link", "two_link_sine", ["sim.timestep=0.001", "controller.k2=1.0", "controller.k3=[3.0, 0.8]",
                                   'controller.approximator={kind="lwnn", layout="online", mu=0.4, '
                                   'eta=1000.0, c_theta=1000.0}']),
    ("panda", "panda_sine", []),
]


@njit
def _bare_compiled(m, d, steps):
    for _ in range(steps):
        kernels.mj_step(m, d)


def bare_python(model, steps) -> float:
    data = mujoco.MjData(model)
    data.ctrl[:] = 0.1
    t = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t) / steps


def bare_compiled(model, steps) -> float:
    data = mujoco.MjData(model)
    data.ctrl[:] = 0.1
    t = time.perf_counter()
    _bare_compiled(model._address, data._address, steps)
    return (time.perf_counter() - t) / steps


def closed(path, overrides, steps, engine) -> tuple[float, dict]:
    dt = scenario.resolve(scenario.load(path, overrides)).control_dt
    t_end = steps * dt
    scn = scenario.load(path, overrides + [f"sim.t_end={t_end}", f'sim.engine="{engine}"',
                                           f"metrics.settle_time={t_end / 2}"])
    res = scenario.resolve(scn)
    setup = runner.build(res)
    r = runner.simulate(setup)
    m = r.metrics
    if m["steps"] < steps:
        raise RuntimeError(f"{path.name}: the run stopped early ({m['stop_reason']})")
    return m["wall_time_s"] / m["steps"], m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=20000, help="control steps per timed run (1 kHz)")
    args = ap.parse_args()
    rows = []
    for arm, scen, extra in ARMS:
        path = ROOT / "scenarios" / f"{scen}.toml"
        res = scenario.resolve(scenario.load(path, extra))
        model = runner.build(res).plant.model
        model_c = model
        # Warm up every path once (numba compilation, caches).
        bare_compiled(model_c, 10)
        closed(path, extra, 200, "compiled")
        samples = {k: [] for k in ("bare_py", "bare_cc", "closed_cc", "closed_py")}
        shares = []
        info = {}
        for _ in range(args.repeats):
            samples["bare_py"].append(bare_python(model, args.steps))
            samples["bare_cc"].append(bare_compiled(model_c, args.steps))
            t, info = closed(path, extra, args.steps, "compiled")
            samples["closed_cc"].append(t)
            shares.append(info.get("nn_time_share", 0.0))
            samples["closed_py"].append(closed(path, extra, args.steps, "python")[0])
        med = {k: statistics.median(v) * 1e6 for k, v in samples.items()}  # us per step
        med["nn_share"] = statistics.median(shares)
        rows.append((arm, res.n, res.control_dt, med, info))

    print(f"median over {args.repeats} interleaved repeats of {args.steps} control steps; "
          f"microseconds per control step")
    head = (f"{'arm':9s} {'n':>2s} {'kHz':>4s} {'bare py':>8s} {'bare cc':>8s} {'loop cc':>8s} {'loop py':>8s} "
            f"{'cc/bare py':>10s} {'cc/bare cc':>10s} {'py/bare py':>10s} {'RTF cc':>7s} "
            f"{'NN share':>8s} {'fields':>6s} {'active':>6s}")
    print(head)
    print("-" * len(head))
    for arm, n, dt, med, info in rows:
        share = med["nn_share"]
        print(f"{arm:9s} {n:2d} {1e-3 / dt:4.0f} {med['bare_py']:8.2f} {med['bare_cc']:8.2f} {med['closed_cc']:8.2f} "
              f"{med['closed_py']:8.2f} {med['closed_cc'] / med['bare_py']:10.2f} "
              f"{med['closed_cc'] / med['bare_cc']:10.2f} {med['closed_py'] / med['bare_py']:10.2f} "
              f"{dt * 1e6 / med['closed_cc']:7.0f} {share:8.0%} {info.get('neurons', 0):6d} "
              f"{info.get('active_fields_mean', 0):6.1f}")
    print("\nbare py: mujoco.mj_step in a Python loop; bare cc: mj_step in a compiled loop;")
    print("loop cc / loop py: full closed loop (controller, NN, step, recording), compiled / Python engine;")
    print("RTF cc: real-time factor of the compiled closed loop (simulated time / wall time);")
    print("NN share: the NN's evaluate + update time over the compiled loop's time (timed in the loop).")


if __name__ == "__main__":
    main()
