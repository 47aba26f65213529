"""Reference-count increments per step of the compiled closed loop (numba's ``NRT_incref``), under gdb.

    python bench/increfs.py [--scenario panda_sine]

Every array an inlined kernel takes, and every ``.ctypes`` of one, costs numba an atomic increment
and a decrement of the array's meminfo, unless the array is borrowed (``kernels.borrowed``, which
:func:`blf_mujoco.phases.run` applies to its records). This runs the scenario's compiled loop for
1000 and then 2000 steps in a child process under ``gdb`` with a counting breakpoint on
``NRT_incref`` and prints the increments per step: (calls in the second run - calls in the first)
/ 1000, so that what a run costs once (its set-up, the last block) cancels. The child imports
``blf_mujoco`` as this process would (``PYTHONPATH=/another/checkout python bench/increfs.py``
counts another revision's loop). Needs gdb on the PATH; slow (a breakpoint hit costs microseconds).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CHILD = r"""
import os, signal, sys
from pathlib import Path
from blf_mujoco import runner, scenario
path = Path(sys.argv[1])
def build(steps):
    t_end = steps * 1e-3
    over = [f"sim.t_end={t_end}", 'sim.engine="compiled"', f"metrics.settle_time={t_end / 2}"]
    return runner.build(scenario.resolve(scenario.load(path, over)))
runner.simulate(build(200))  # compiled and warm
a, b = build(1000), build(2000)
os.kill(os.getpid(), signal.SIGTRAP)
runner.simulate(a)
os.kill(os.getpid(), signal.SIGTRAP)
runner.simulate(b)
os.kill(os.getpid(), signal.SIGTRAP)
"""

_GDB = """set pagination off
set breakpoint pending on
handle SIGSEGV nostop noprint pass
run
break NRT_incref
ignore 1 1000000000
continue
info breakpoints
continue
info breakpoints
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="panda_sine")
    args = ap.parse_args()
    if shutil.which("gdb") is None:
        sys.exit("bench/increfs.py needs gdb on the PATH")
    path = ROOT / "scenarios" / f"{args.scenario}.toml"
    with tempfile.TemporaryDirectory() as tmp:
        child, cmds = Path(tmp) / "child.py", Path(tmp) / "gdb.cmds"
        child.write_text(_CHILD)
        cmds.write_text(_GDB)
        out = subprocess.run(["gdb", "-q", "-batch", "-x", str(cmds), "--args", sys.executable, str(child), str(path)],
                             capture_output=True, text=True).stdout
    hits = [int(h) for h in re.findall(r"breakpoint already hit (\d+) time", out)]
    if len(hits) < 2:
        sys.exit("gdb did not report the breakpoint's hits:\n" + out[-2000:])
    first, both = hits[0], hits[1]
    print(f"{args.scenario}: {(both - 2 * first) / 1000:.1f} NRT_incref calls per control step "
          f"(1000-step run: {first}, then 2000-step run: {both - first})")


if __name__ == "__main__":
    main()
