"""Where a compiled closed-loop step spends its time, in parts (thread CPU time, microseconds per
control step; the machine's other load left out as far as a CPU clock can).

    python bench/loop_parts.py [--arm panda] [--steps 20000] [--repeats 5]

MuJoCo's pieces, each in a compiled loop of its own with MuJoCo's stage timers paused as the loop
pauses them (blf_mujoco/stage_timers.py):

  mj_step                  the plant's step alone, on the closed loop's trajectory (as
                           bench/closed_loop.py times it)
  mj_step2 + mj_step1      the same step split as the loop runs it (f is scored between them)
  nominal M(q)             kernels.nominal_mass_matrix: mj_kinematics, mj_comPos, mj_crb,
                           mj_factorM, mj_fullM on the nominal model (what the law needs, eq. 12)
  solve, 3 right-hand sides  mj_solveM with the nominal factorisation (u, M^-1 e3, M_n^-1 tau_a)

and the driver's parts over whole runs (``Loop.step_to`` and ``Loop.finish``): the compiled step
(``phases.run``: all phases, MuJoCo included), the recorder (online metrics and the kept rows,
``Recorder.consume``), of it the metrics (``Accumulator.update``), the input blocks
(``Loop._fill``) and the parameter change per period (``Loop._close_window``).

Every figure is the minimum over the repeats (thread CPU time: on a shared virtual machine the
noise of other guests only ever adds to it).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from blf_mujoco import kernels, loop, metrics, recording, runner, scenario, stage_timers

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = {"one_link": "paper_one_link_corrected", "serial_arm4": "serial_arm4_sine", "ur5": "ur5_sine",
             "panda": "panda_sine", "xarm7": "xarm7_sine"}


@njit
def _steps(m, d, ctrl_in, ctrl, split):
    for k in range(ctrl.shape[0]):
        for i in range(ctrl_in.shape[0]):
            ctrl_in[i] = ctrl[k, i]
        if split:
            kernels.mj_step2(m, d)
            kernels.mj_step1(m, d)
        else:
            kernels.mj_step(m, d)


@njit
def _nominal(m, d, qpos, q, M, steps):
    for k in range(steps):
        kernels.nominal_mass_matrix(m, d, qpos, q[k], M)


@njit
def _solve(m, d, x, y, steps):
    for _ in range(steps):
        kernels.mj_solveM(m, d, x.ctypes.data, y.ctypes.data, 3)


_PARTS = {"run": (loop, "run"), "consume": (recording.Recorder, "consume"),
          "metrics": (metrics.Accumulator, "update"), "fill": (loop.Loop, "_fill"),
          "param_change": (loop.Loop, "_close_window"), "total": None}
_SPENT = dict.fromkeys(_PARTS, 0.0)


def _timed(key, f):
    def g(*args, **kwargs):
        c = time.thread_time()
        try:
            return f(*args, **kwargs)
        finally:
            _SPENT[key] += time.thread_time() - c
    return g


for _key, _where in _PARTS.items():
    if _where is not None:
        setattr(_where[0], _where[1], _timed(_key, getattr(*_where)))
loop.Loop.step_to = _timed("total", loop.Loop.step_to)
loop.Loop.finish = _timed("total", loop.Loop.finish)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arm", default="panda", choices=sorted(SCENARIOS))
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    path = ROOT / "scenarios" / f"{SCENARIOS[args.arm]}.toml"
    t_end = args.steps * scenario.resolve(scenario.load(path, [])).control_dt
    over = [f"sim.t_end={t_end}", 'sim.engine="compiled"', f"metrics.settle_time={t_end / 2}"]

    def run_once():
        setup = runner.build(scenario.resolve(scenario.load(path, over)))
        for key in _SPENT:
            _SPENT[key] = 0.0
        return setup, runner.simulate(setup)

    setup, r = run_once()  # warm-up, and the trajectory MuJoCo's pieces are timed on
    m, nm = setup.plant.model, setup.nominal.model
    ctrl = np.ascontiguousarray(np.clip(r.series["tau_applied"], m.actuator_ctrlrange[:, 0],
                                        m.actuator_ctrlrange[:, 1]))
    q = np.ascontiguousarray(r.series["q_meas"])
    dn = mujoco.MjData(nm)
    M = np.zeros((nm.nv, nm.nv))
    x, y = np.zeros((3, nm.nv)), np.ones((3, nm.nv))
    pieces = {"mj_step": [], "mj_step2 + mj_step1": [], "nominal M(q)": [], "solve, 3 right-hand sides": []}
    parts = {k: [] for k in _PARTS}
    for _ in range(args.repeats):
        with stage_timers.paused():  # as the closed loop runs MuJoCo (blf_mujoco/stage_timers.py)
            _pieces(m, nm, dn, r, ctrl, q, M, x, y, pieces)
        _, r2 = run_once()
        for key in _PARTS:
            parts[key].append(_SPENT[key] / r2.metrics["steps"])
    print(f"{args.arm} ({SCENARIOS[args.arm]}), {args.steps} control steps, {args.repeats} repeats; "
          f"thread CPU time, microseconds per control step")
    for name, v in pieces.items():
        print(f"  {name:32s} {min(v) * 1e6:7.2f}   (minimum)")
    labels = {"total": "closed loop (step_to + finish)", "run": "  compiled step (phases.run)",
              "consume": "  recorder (consume)", "metrics": "    of it, online metrics",
              "fill": "  input blocks (_fill)", "param_change": "  parameter change per period"}
    for key in ("total", "run", "consume", "metrics", "fill", "param_change"):
        print(f"  {labels[key]:32s} {min(parts[key]) * 1e6:7.2f}   (minimum)")


def _pieces(m, nm, dn, r, ctrl, q, M, x, y, pieces) -> None:
    """MuJoCo's pieces, each in a compiled loop of its own, once (appended to ``pieces``)."""
    for name, split in (("mj_step", False), ("mj_step2 + mj_step1", True)):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = r.metrics["q0"], r.metrics["qd0"]
        if split:
            mujoco.mj_step1(m, d)
        c = time.thread_time()
        _steps(m._address, d._address, d.ctrl, ctrl, split)
        pieces[name].append((time.thread_time() - c) / len(ctrl))
    c = time.thread_time()
    _nominal(nm._address, dn._address, dn.qpos, q, M, len(q))
    pieces["nominal M(q)"].append((time.thread_time() - c) / len(q))
    c = time.thread_time()
    _solve(nm._address, dn._address, x, y, len(q))
    pieces["solve, 3 right-hand sides"].append((time.thread_time() - c) / len(q))


if __name__ == "__main__":
    main()
