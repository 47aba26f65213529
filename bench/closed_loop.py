"""Cost per control step of the closed loop against a bare MuJoCo step, side by side.

    python bench/closed_loop.py [--repeats 7] [--steps 20000]

For each shipped arm (the one-link and two-link arms, the 4-link serial arm, UR5, Panda, xArm7:
their scenarios, all at 1 kHz with the NN of the scenario) and in one process, interleaved and
repeated, it times:

  mj_step, Python loop    ``d.ctrl[:] = u; mujoco.mj_step(m, d)`` in a Python for-loop, replaying
                          the torques the closed loop applied, from its initial state (the same
                          trajectory, so the same physics: no joint limit reached that the closed
                          loop does not reach)
  mj_step, compiled loop  the same, called from a numba loop (MuJoCo's own cost)
  mj_step, timers on      the same with MuJoCo's stage timers as the bindings install them (a clock
                          read at each stage's start and end, blf_mujoco/stage_timers.py); the
                          closed loop pauses them, so the other mj_step columns are timed paused too
  closed loop, compiled   the one loop (blf_mujoco/loop.py) with the BLF law + NN compiled in it:
                          observe, control (the nominal model's CRB and a solve, the NN), actuate,
                          score, step, record, check, and the recording of each block (online
                          metrics, the kept rows, the parameter change per period)
  closed loop, Python     the same loop with the controller called back into Python each step
                          (sim.engine = "python": the way every other controller runs)

Each is timed twice: the wall clock (``time.perf_counter``; the closed loop's is the run's own
``wall_time_s``) and the thread's CPU time (``time.thread_time``; for the closed loop over the
same region, ``Loop.step_to`` and ``Loop.finish``), which leaves out the time the process waited
for a core on a shared machine. It prints microseconds per control step (the wall clock's median
over the repeats, the CPU clock's minimum: on a shared virtual machine another guest holding the
core still adds CPU time to the thread, and such noise only ever adds), the
closed loop's ratio to mj_step in a compiled loop (the target: Panda <= 1.45, every arm <= 1.7)
and to mj_step in a Python loop, the real-time factor and the NN's share of the compiled loop
(``nn_time_share``: the NN's evaluate and update timed inside the loop).
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from blf_mujoco import kernels, loop, runner, scenario, stage_timers

ROOT = Path(__file__).resolve().parent.parent
ARMS = [
    ("one_link", "paper_one_link_corrected", []),
    # The same arm and reference as two_link_sine, at 1 kHz with the online NN like the others.
    ("two_link", "two_link_sine", ["sim.timestep=0.001", "controller.k2=1.0", "controller.k3=[3.0, 0.8]",
                                   'controller.approximator={kind="lwnn", layout="online", mu=0.4, '
                                   'eta=1000.0, c_theta=1000.0}']),
    ("serial_arm4", "serial_arm4_sine", []),
    ("ur5", "ur5_sine", []),
    ("panda", "panda_sine", []),
    ("xarm7", "xarm7_sine", []),
]


@njit
def _bare_compiled(m, d, ctrl_in, ctrl):
    for k in range(ctrl.shape[0]):
        for i in range(ctrl_in.shape[0]):
            ctrl_in[i] = ctrl[k, i]
        kernels.mj_step(m, d)


def _data(model, start):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = start
    return data


def bare_python(model, start, ctrl) -> tuple[float, float]:
    """(wall, CPU) seconds per mj_step in a Python loop, from the state ``start`` = (q0, q'0)
    with the torques ``ctrl`` (one row a step), MuJoCo's stage timers paused as in the loop."""
    data = _data(model, start)
    with stage_timers.paused():
        t, c = time.perf_counter(), time.thread_time()
        for row in ctrl:
            data.ctrl[:] = row
            mujoco.mj_step(model, data)
        return (time.perf_counter() - t) / len(ctrl), (time.thread_time() - c) / len(ctrl)


def bare_compiled(model, start, ctrl, timers: bool = False) -> tuple[float, float]:
    """(wall, CPU) seconds per mj_step in a compiled loop, as :func:`bare_python`; with
    ``timers``, MuJoCo's stage timers as the bindings install them."""
    data = _data(model, start)
    with contextlib.nullcontext() if timers else stage_timers.paused():
        t, c = time.perf_counter(), time.thread_time()
        _bare_compiled(model._address, data._address, data.ctrl, ctrl)
        return (time.perf_counter() - t) / len(ctrl), (time.thread_time() - c) / len(ctrl)


_CPU = [0.0]  # the thread's CPU seconds inside Loop.step_to and Loop.finish (the run's timed region)


def _cpu_timed(method):
    def timed(*args, **kwargs):
        c = time.thread_time()
        try:
            return method(*args, **kwargs)
        finally:
            _CPU[0] += time.thread_time() - c
    return timed


loop.Loop.step_to = _cpu_timed(loop.Loop.step_to)
loop.Loop.finish = _cpu_timed(loop.Loop.finish)


def closed(path, overrides, steps, engine) -> tuple[float, float, dict, runner.RunResult]:
    """(wall, CPU) seconds per control step of the closed loop, the run's metrics and result."""
    dt = scenario.resolve(scenario.load(path, overrides)).control_dt
    t_end = steps * dt
    scn = scenario.load(path, overrides + [f"sim.t_end={t_end}", f'sim.engine="{engine}"',
                                           f"metrics.settle_time={t_end / 2}"])
    setup = runner.build(scenario.resolve(scn))
    _CPU[0] = 0.0
    r = runner.simulate(setup)
    m = r.metrics
    if m["steps"] < steps:
        raise RuntimeError(f"{path.name}: the run stopped early ({m['stop_reason']})")
    return m["wall_time_s"] / m["steps"], _CPU[0] / m["steps"], m, r


def replay(model, r: runner.RunResult) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """The start state and the motors' inputs of a closed-loop run (ctrl = tau_applied clamped to
    the ctrlrange, as the loop's plant step sets it): mj_step alone is timed on the same
    trajectory, so it does the same physics (a constant ctrl would drive the arm into its joint
    limits, where MuJoCo's constraint solver works and a step costs more)."""
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    ctrl = np.ascontiguousarray(np.clip(r.series["tau_applied"], lo, hi))
    return (np.array(r.metrics["q0"]), np.array(r.metrics["qd0"])), ctrl


def constrained_steps(model, start, ctrl) -> int:
    """Steps of mj_step with constraints active (``nefc > 0``: a joint at its limit) under ``ctrl``."""
    data = _data(model, start)
    hits = 0
    for row in ctrl:
        data.ctrl[:] = row
        mujoco.mj_step(model, data)
        hits += data.nefc > 0
    return int(hits)


KEYS = ("bare_py", "bare_cc", "bare_cc_timers", "closed_cc", "closed_py")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20000, help="control steps per timed run (1 kHz)")
    ap.add_argument("--arms", nargs="*", default=[a[0] for a in ARMS], choices=[a[0] for a in ARMS],
                    help="arms to time (default: all)")
    args = ap.parse_args()
    rows = []
    for arm, scen, extra in ARMS:
        if arm not in args.arms:
            continue
        path = ROOT / "scenarios" / f"{scen}.toml"
        res = scenario.resolve(scenario.load(path, extra))
        model = runner.build(res).plant.model
        # Warm up every path once (numba compilation, caches); the inputs mj_step is timed with.
        closed(path, extra, 200, "python")
        start, ctrl = replay(model, closed(path, extra, args.steps, "compiled")[3])
        bare_compiled(model, start, ctrl[:10])
        limits = (constrained_steps(model, start, ctrl), constrained_steps(model, start, np.full_like(ctrl, 0.1)))
        wall = {k: [] for k in KEYS}
        cpu = {k: [] for k in KEYS}
        shares = []
        info = {}
        for _ in range(args.repeats):
            for key, f, a in (("bare_py", bare_python, (model, start, ctrl)),
                              ("bare_cc", bare_compiled, (model, start, ctrl)),
                              ("bare_cc_timers", bare_compiled, (model, start, ctrl, True)),
                              ("closed_cc", closed, (path, extra, args.steps, "compiled")),
                              ("closed_py", closed, (path, extra, args.steps, "python"))):
                w, c, *more = f(*a)
                wall[key].append(w)
                cpu[key].append(c)
                if key == "closed_cc":
                    info = more[0]
                    shares.append(info.get("nn_time_share", 0.0))
        # us per step: the wall clock's median; the CPU clock's minimum (a shared virtual machine's
        # noise, another guest holding the core, only ever adds CPU time to a thread)
        med = {"wall": {k: statistics.median(v) * 1e6 for k, v in wall.items()},
               "cpu": {k: min(v) * 1e6 for k, v in cpu.items()}}
        rows.append((arm, res.n, res.control_dt, med, statistics.median(shares), info, limits))

    import blf_mujoco

    print(f"blf_mujoco from {Path(blf_mujoco.__file__).parent}; {args.repeats} interleaved "
          f"repeats of {args.steps} control steps; microseconds per control step")
    for clock, title in (("wall", "wall clock (time.perf_counter), median"),
                         ("cpu", "thread CPU time (time.thread_time), minimum")):
        print(f"\n{title}")
        head = (f"{'arm':11s} {'n':>2s} {'kHz':>4s} {'mj_step py':>10s} {'mj_step cc':>10s} {'+timers':>8s} "
                f"{'loop cc':>8s} {'loop py':>8s} {'cc/step cc':>10s} {'cc/+timers':>10s} {'cc/step py':>10s} "
                f"{'py/step py':>10s} {'RTF cc':>7s}"
                + (f" {'NN share':>8s} {'fields':>6s} {'active':>6s} {'limits':>13s}" if clock == "wall" else ""))
        print(head)
        print("-" * len(head))
        for arm, n, dt, med, share, info, limits in rows:
            m = med[clock]
            line = (f"{arm:11s} {n:2d} {1e-3 / dt:4.0f} {m['bare_py']:10.2f} {m['bare_cc']:10.2f} "
                    f"{m['bare_cc_timers']:8.2f} {m['closed_cc']:8.2f} {m['closed_py']:8.2f} "
                    f"{m['closed_cc'] / m['bare_cc']:10.2f} {m['closed_cc'] / m['bare_cc_timers']:10.2f} "
                    f"{m['closed_cc'] / m['bare_py']:10.2f} {m['closed_py'] / m['bare_py']:10.2f} "
                    f"{dt * 1e6 / m['closed_cc']:7.0f}")
            if clock == "wall":
                line += (f" {share:8.0%} {info.get('neurons', 0):6d} {info.get('active_fields_mean', 0):6.1f}"
                         f" {limits[0]:6d}/{limits[1]:6d}")
            print(line)
    print("\nmj_step py / cc: mujoco.mj_step in a Python / a compiled loop, MuJoCo's stage timers paused as the")
    print("closed loop pauses them; +timers: mj_step cc with the timers the bindings install (cc/+timers: the")
    print("closed loop over it); loop cc / py: the full closed")
    print("loop (controller, NN, step, scoring, recording), compiled / Python engine; cc/step cc: the")
    print("compiled closed loop over mj_step in a compiled loop (targets: Panda <= 1.45, every arm <= 1.7);")
    print("cc/step py: over mj_step in a Python loop; RTF cc: simulated time / wall time of the compiled")
    print("loop; NN share: the NN's evaluate + update over the compiled loop's time (timed in the loop);")
    print("limits: steps with a joint at its limit (MuJoCo's constraints active) when mj_step replays the")
    print("closed loop's torques / under a constant ctrl of 0.1 (the baseline this bench used before).")


if __name__ == "__main__":
    main()
