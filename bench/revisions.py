"""The compiled closed loop's cost per step at two revisions of this repository, side by side.

    python bench/revisions.py BEFORE [AFTER] [--rounds 3] [--repeats 7] [--steps 20000]

Each revision (a commit, a branch, a tag; AFTER defaults to the working tree) is checked out into a
temporary ``git worktree`` and timed there, in a process of its own, with this interpreter: for
every arm of bench/closed_loop.py (its scenarios and overrides, its timed region ``Loop.step_to`` +
``Loop.finish``), the thread CPU time per control step of the compiled closed loop. The two
revisions alternate, round after round, so that both see the same machine; each figure is the
minimum over all its runs (on a shared virtual machine the noise of other guests only ever adds
CPU time). The first round of each revision also compiles its kernels (its own numba cache, in its
worktree); each arm is warmed up before it is timed. The worktrees are removed after. The code is
the revision's; the shipped data (models/, scenarios/) is what the installed ``blf_mujoco`` finds,
so a revision that changes an arm's files is timed with today's.

Prints one line per arm: before, after (microseconds per control step) and the change.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Run inside a revision's worktree: that revision's bench/closed_loop.py gives the arms and the timing.
_CHILD = r"""
import json, sys
sys.path.insert(0, "bench")
import closed_loop as cl
repeats, steps = int(sys.argv[1]), int(sys.argv[2])
out = {}
for arm, scen, extra in cl.ARMS:
    path = cl.ROOT / "scenarios" / f"{scen}.toml"
    cl.closed(path, extra, 200, "compiled")
    out[arm] = min(cl.closed(path, extra, steps, "compiled")[1] for _ in range(repeats)) * 1e6
print(json.dumps(out))
"""


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout


def _time(tree: Path, repeats: int, steps: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run([sys.executable, "-c", _CHILD, str(repeats), str(steps)], cwd=tree, env=env, check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before", help="a revision (commit, branch, tag)")
    ap.add_argument("after", nargs="?", default=None, help="a revision (default: the working tree)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7, help="runs per arm per round")
    ap.add_argument("--steps", type=int, default=20000, help="control steps per run (1 kHz)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="blf-revisions-") as tmp:
        trees = {}
        for label, rev in (("before", args.before), ("after", args.after)):
            if rev is None:
                trees[label] = ROOT
                continue
            tree = Path(tmp) / label
            _git("worktree", "add", "--detach", "--quiet", str(tree), _git("rev-parse", rev).strip())
            trees[label] = tree
        try:
            best: dict[str, dict[str, float]] = {"before": {}, "after": {}}
            for _ in range(args.rounds):
                for label, tree in trees.items():
                    for arm, us in _time(tree, args.repeats, args.steps).items():
                        best[label][arm] = min(us, best[label].get(arm, float("inf")))
        finally:
            for tree in trees.values():
                if tree != ROOT:
                    _git("worktree", "remove", "--force", str(tree))
    after = args.after or "working tree"
    print(f"compiled closed loop, thread CPU us per control step, minimum over {args.rounds} rounds x "
          f"{args.repeats} runs of {args.steps} steps; before = {args.before}, after = {after}")
    print(f"{'arm':12s} {'before':>8s} {'after':>8s} {'change':>8s}")
    for arm, b in best["before"].items():
        a = best["after"].get(arm, float("nan"))
        print(f"{arm:12s} {b:8.2f} {a:8.2f} {a / b - 1:+8.0%}")


if __name__ == "__main__":
    main()
