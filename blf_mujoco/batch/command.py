"""What the sweep and benchmark commands share around a batch: the folder's lock, the size
check, the line printed before the first run, the progress bar, and the error for a swept key
that is not a key of the scenario."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from blf_mujoco import outputs
from blf_mujoco.batch.points import MAX_POINTS, _remove_stale_temps
from blf_mujoco.errors import ScenarioError


# ------------------------------------------------------------------------------ the folder's lock
def lock(out: Path):
    """An exclusive, non-blocking lock on ``out/.lock``, held as long as the returned file is open."""
    path = out / ".lock"
    if path.is_dir() or (path.exists() and not path.is_file()):
        raise ScenarioError(str(path), "", "is not a lock file (a folder or another kind of file is there): "
                                           "this folder is not a sweep's or a benchmark's")
    try:
        fh = open(path, "a+")  # noqa: SIM115  (closed by the caller)
    except OSError as exc:
        raise outputs.output_error(path, exc) from None
    try:
        try:
            import fcntl
        except ImportError:  # Windows
            import msvcrt

            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
        else:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        holder = fh.read().strip()
        fh.close()
        raise ScenarioError(str(path), "", "another sweep or benchmark is running into this folder"
                            + (f" (pid {holder})" if holder.isdigit() else "")
                            + " and holds this lock; wait for it to end or choose another --out") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def cleanup(out: Path) -> None:
    """Leftovers of a batch process that was killed (SIGKILL) in ``out``: its temporary files."""
    _remove_stale_temps(Path(out))


def check_size(count: int, allow: bool, what: str, source: str, key: str) -> None:
    """Refuse more than :data:`MAX_POINTS` points unless ``allow`` (``--yes``)."""
    if count > MAX_POINTS and not allow:
        raise ScenarioError(source, key, f"{count:,} {what}: more than {MAX_POINTS:,} runs (give --yes to run them "
                                         f"anyway, or fewer values)")


def describe(count: int, per_point_s: float | None, workers: int) -> str:
    """``N points, about T on W workers`` for the line printed before the first run."""
    if per_point_s is None:
        return f"{count:,} points on {workers} worker(s)"
    total = count * per_point_s / max(workers, 1)
    return f"{count:,} points, about {_duration(total)} on {workers} worker(s) (estimated)"


def _duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def scenario_key_error(exc: ScenarioError, keys: list[str]) -> str | None:
    """The swept (or set) key that an error says is not a key of the scenario, if it does."""
    for k in keys:
        if exc.message == "unknown key" and (exc.key == k or k.startswith(exc.key + ".")):
            return k
        if exc.message.startswith("is a value, not a table") and k.startswith(exc.key + "."):
            return k
    return None


def progress_bar(progress: bool, name: str, total: int):
    """A tqdm bar on stderr counting a batch's runs (None without ``progress``)."""
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="run", smoothing=0.1, file=sys.stderr)
