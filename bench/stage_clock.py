"""How often MuJoCo reads its stage clock: per ``mj_step`` and per closed-loop step, for each arm.

    python bench/stage_clock.py [--steps 2000]

The ``mujoco`` bindings install a clock callback in MuJoCo's ``mjcb_time`` (blf_mujoco/stage_timers.py);
MuJoCo calls it at the start and the end of every timed stage. Here a counting callback takes its
place for the count: once for ``mj_step`` replaying the closed loop's torques, once for the closed
loop itself with the loop's pause of the timers lifted (so that the callback is called as it would
be without the pause). Prints the calls per step. What the reads cost is the ``+ timers`` column of
bench/closed_loop.py.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes

import mujoco
from closed_loop import ARMS, ROOT, replay

from blf_mujoco import kernels, runner, scenario, stage_timers

_SLOT = ctypes.c_void_p.in_dll(ctypes.CDLL(kernels.libmujoco_path()), "mjcb_time")
_CALLS = [0]


@ctypes.CFUNCTYPE(ctypes.c_double)
def _counting() -> float:
    _CALLS[0] += 1
    return 0.0


@contextlib.contextmanager
def _counted():
    saved = _SLOT.value
    _SLOT.value = ctypes.cast(_counting, ctypes.c_void_p).value
    _CALLS[0] = 0
    try:
        yield _CALLS
    finally:
        _SLOT.value = saved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    print(f"{'arm':12s} {'per mj_step':>12s} {'per loop step':>14s}")
    for arm, scen, extra in ARMS:
        path = ROOT / "scenarios" / f"{scen}.toml"
        t_end = args.steps * scenario.resolve(scenario.load(path, extra)).control_dt
        over = extra + [f"sim.t_end={t_end}", 'sim.engine="compiled"', f"metrics.settle_time={t_end / 2}"]
        setup = runner.build(scenario.resolve(scenario.load(path, over)))
        unpaused = stage_timers.paused
        stage_timers.paused = contextlib.nullcontext  # the loop's pause lifted, for the count only
        try:
            with _counted() as calls:
                r = runner.simulate(setup)
            loop_calls = calls[0] / r.metrics["steps"]
        finally:
            stage_timers.paused = unpaused
        model = setup.plant.model
        (q0, qd0), ctrl = replay(model, r)
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = q0, qd0
        with _counted() as calls:
            for row in ctrl:
                data.ctrl[:] = row
                mujoco.mj_step(model, data)
        print(f"{arm:12s} {calls[0] / len(ctrl):12.1f} {loop_calls:14.1f}")


if __name__ == "__main__":
    main()
