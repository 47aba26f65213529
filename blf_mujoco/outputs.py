"""The outputs of one run, written whole or not at all.

A run's folder (``runs/<scenario.name>`` or ``--out``) is checked before the simulation starts
(:class:`RunFolder`: not a file, not under /proc, /sys or /dev, its parent writable), filled in a
hidden staging folder beside it while the run goes (the time series stream there,
:class:`blf_mujoco.recording.DiskSink`), and renamed into place at the end (:meth:`RunFolder.commit`).
A reader therefore sees the previous run's folder or this one's, whole, never a mixture, and a
rerun into a used folder leaves nothing of the earlier run behind. Two runs into the same folder
at once each commit whole; the last one to finish is what the folder holds.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path

import numpy as np

from blf_mujoco import metrics
from blf_mujoco.errors import ScenarioError
from blf_mujoco.scenario import Resolved, to_toml

_SPECIAL = ("/proc", "/sys", "/dev")


def check_output_path(path: Path, what: str, source: str, folder: bool) -> Path:
    """Refuse, before a run, an output path that cannot be written: one line naming it."""
    path = Path(path)
    absolute = Path(os.path.abspath(path))
    if any(absolute == Path(s) or Path(s) in absolute.parents for s in _SPECIAL):
        raise ScenarioError(source, what, f"cannot write to {path}: a system folder")
    if folder and path.exists() and not path.is_dir():
        raise ScenarioError(source, what, f"{path} exists and is not a folder")
    if not folder and path.is_dir():
        raise ScenarioError(source, what, f"{path} is a folder, not a file")
    parent = absolute.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ScenarioError(source, what, f"cannot write to {path}: {parent} is not a writable folder")
    if not folder and path.exists() and not os.access(path, os.W_OK):
        raise ScenarioError(source, what, f"cannot write to {path}: not writable")
    return path


def write_text_atomic(path: Path, text: str) -> None:
    """Write a file whole: a temporary file beside it, renamed over it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:12]}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


class RunFolder:
    """A run's output folder: checked at construction, staged, committed or aborted."""

    def __init__(self, out: Path, source: str = "", what: str = "--out"):
        self.out = check_output_path(Path(out), what, source, folder=True)
        parent = Path(os.path.abspath(self.out)).parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.staging = parent / f".{self.out.name}.tmp-{uuid.uuid4().hex[:12]}"
            self.staging.mkdir()
        except OSError as exc:
            raise ScenarioError(source, what, f"cannot write to {self.out}: {exc.strerror}") from None

    def commit(self) -> Path:
        """Put the staged outputs in place of the folder (replacing an earlier run's folder)."""
        target = Path(os.path.abspath(self.out))
        while True:
            try:
                os.rename(self.staging, target)  # atomic; fails if target is a non-empty folder
                return self.out
            except OSError:
                if not target.exists():
                    raise
            trash = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:12]}"
            try:
                os.rename(target, trash)
            except FileNotFoundError:  # another run moved it first
                continue
            shutil.rmtree(trash, ignore_errors=True)

    def abort(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)


def write_outputs(result, res: Resolved, out_dir: Path, plots: bool = True) -> list[Path]:
    """metrics.json, timeseries.npz (unless the series were streamed there), scenario.toml (resolved)
    and the Fig. 1 panels, into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    p = out_dir / "timeseries.npz"
    if not p.exists():
        np.savez_compressed(p, joint_names=np.array(res.joint_names), **dict(result.series))
    written.append(p)
    p = out_dir / "scenario.toml"
    p.write_text(f"# resolved from {res.scenario.source}\n" + to_toml(res.to_dict()), encoding="utf-8")
    written.append(p)
    if plots and res.cfg.output.plots:
        from blf_mujoco import plots as plotting

        written += plotting.fig1(result.preview, res, out_dir)
    p = out_dir / "metrics.json"  # last: a folder with metrics.json is a finished run
    p.write_text(json.dumps(metrics.jsonable(result.metrics), indent=2) + "\n", encoding="utf-8")
    written.append(p)
    return written
