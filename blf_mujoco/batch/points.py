"""A batch's points: what a point's result depends on (its fingerprint, :func:`fingerprint`,
compared by :func:`stale_reason`) and :func:`run_point`, the one function that runs a point in
whatever process executes it."""

from __future__ import annotations

import hashlib
import json
import os
import signal
from functools import lru_cache
from pathlib import Path
from typing import Any

from blf_mujoco import outputs
from blf_mujoco.errors import ScenarioError

#: Most points one sweep or benchmark runs without ``--yes`` (each point is one run; at about
#: 0.5 s a run on 2 cores this is about 7 hours).
MAX_POINTS = 100_000

#: Row statuses of points without metrics: invalid for their values (the scenario is refused),
#: outside the controller's domain (its law is undefined at the initial state: never redrawn),
#: a run that did not finish (its worker died), or a controller that raised.
NO_METRICS = ("invalid", "outside_domain", "failed")

#: The first seed ``blf-mujoco tune`` runs (blf_mujoco/tuning/): a benchmark evaluates seeds 0 .. seeds - 1,
#: at most this many, so tuned gains are never scored on the draws they were chosen on.
TUNING_SEED_BASE = 1_000_000

#: Test-only hook (tests/test_sweep_failures.py), not for use: when this environment variable is
#: set, a point whose label holds ``key=value`` equal to it (say ``controller.k1=0.4``) kills the process
#: running it with SIGKILL right after writing ``params.json``, as the OS does to a worker that
#: runs out of memory.
TEST_KILL_ENV = "BLF_MUJOCO_TEST_SWEEP_KILL"


# ------------------------------------------------------------------------------- fingerprints
def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@lru_cache(maxsize=1)
def code_identity() -> str:
    """Hash of the package's code and data files, and of the MuJoCo and NumPy versions: a point
    computed by other code is never reused."""
    import mujoco
    import numpy as np

    from blf_mujoco import __version__

    root = Path(__file__).resolve().parent.parent  # the package blf_mujoco
    h = hashlib.sha256(f"{__version__} mujoco {mujoco.__version__} numpy {np.__version__}".encode())
    for p in sorted(root.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".nbi", ".nbc"):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    # The shipped models and scenarios (top-level folders in a checkout, package data in a wheel).
    from blf_mujoco import arms, scenario

    # In a fixed order (a set's order changes with the process's hash seed: the identity did too).
    for folder in sorted({Path(arms.MODELS_DIR).resolve(), Path(scenario.SCENARIOS_DIR).resolve()}):
        if root not in folder.parents:
            for p in sorted(folder.rglob("*")):
                if p.is_file() and "__pycache__" not in p.parts:
                    h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _plugin_identity(specs: tuple[str, ...]) -> dict[str, str]:
    """Hash of each ``--plugin`` module's source (its file, for a module by name)."""
    import importlib.util

    out = {}
    for spec in specs:
        name = spec.split("=", 1)[1] if spec.startswith("--allow-import=") else spec
        path = Path(name) if name.endswith(".py") or "/" in name else None
        if path is None:
            try:
                found = importlib.util.find_spec(name) if name else None
            except (ImportError, ValueError):
                found = None
            origin = getattr(found, "origin", None) if found is not None else None
            path = Path(origin) if origin and origin not in ("built-in", "frozen") else None
        try:
            out[spec] = _sha(path.read_bytes())[:16] if path is not None else "?"
        except OSError:
            out[spec] = "?"
    return out


def _files_named(table: Any) -> list[str]:
    """Every string of a resolved scenario that names an existing file (absolute paths)."""
    found, stack = [], [table]
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            stack.extend(v.values())
        elif isinstance(v, (list, tuple)):
            stack.extend(v)
        elif isinstance(v, str) and os.path.isabs(v) and os.path.isfile(v):
            found.append(v)
    return sorted(set(found))


def fingerprint(resolved_toml: str, resolved: dict, plugins: tuple[str, ...]) -> dict:
    """What a point's result depends on, each part hashed: the resolved scenario, the files it
    names, the code and the plugins (:func:`stale_reason` compares two)."""
    files = {}
    for f in _files_named(resolved):
        try:
            files[f] = _sha(Path(f).read_bytes())[:16]
        except OSError:
            files[f] = "?"
    parts = {"scenario": _sha(resolved_toml.encode())[:16], "files": files, "code": code_identity(),
             "plugins": _plugin_identity(plugins)}
    parts["key"] = _sha(json.dumps(parts, sort_keys=True).encode())[:16]
    return parts


def stale_reason(old: dict | None, new: dict) -> str:
    """Why a point's stored result is not reused (old fingerprint against new), in a few words."""
    if not isinstance(old, dict) or "key" not in old:
        return "written by another version (no fingerprint)"
    if old.get("scenario") != new["scenario"]:
        return "its scenario changed"
    changed = [f for f in set(old.get("files", {})) | set(new["files"])
               if old.get("files", {}).get(f) != new["files"].get(f)]
    if changed:
        return "file changed: " + ", ".join(sorted(changed))
    if old.get("code") != new["code"]:
        return "the code changed (blf_mujoco, MuJoCo or NumPy)"
    if old.get("plugins") != new["plugins"]:
        return "a plugin changed: " + ", ".join(sorted(set(old.get("plugins", {})) ^ set(new["plugins"]) or
                                                       {k for k in new["plugins"] if old.get("plugins", {}).get(k)
                                                        != new["plugins"][k]}))
    return "its fingerprint changed"


# ------------------------------------------------------------------------------- one point
def _metrics_ok(m: Any) -> bool:
    return isinstance(m, dict) and all(k in m for k in ("status", "t_end", "steps", "rms_e1", "violations"))


def read_json(path: Path) -> Any:
    """A JSON file, or None if it is missing or unreadable (a corrupt file is not a result)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _remove_stale_temps(folder: Path) -> None:
    """Temporary files of writers that died (``.<name>.tmp-<pid>-<random>``)."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for p in entries:
        name = p.name
        if name.startswith(".") and ".tmp-" in name:
            pid = name.rsplit(".tmp-", 1)[1].split("-", 1)[0]
            if pid.isdigit() and int(pid) != os.getpid() and not outputs._pid_alive(int(pid)):
                try:
                    p.unlink()
                except OSError:
                    pass


def run_point(run_dir: str, toml_text: str, source: str, params: dict, keep_timeseries: bool = False,
              plugin_specs: tuple[str, ...] = ()) -> dict:
    """Run one point (in whatever process executes it); returns ``{"status", "metrics"}`` or
    ``{"status", "error"}`` for the parent to make its row.

    ``toml_text`` is the point's resolved scenario, written as ``scenario.toml`` and run as it is
    (so the folder reruns with ``blf-mujoco run``). ``plugin_specs``: the ``--plugin`` modules of
    the batch, imported first (once per process). Writes ``params.json`` and ``scenario.toml``
    first and ``metrics.json`` last; a point refused when it is built (an initial state outside the
    controller's domain, say) writes ``error.json``. A full disk is an
    :class:`~blf_mujoco.outputs.OutputError`: the parent stops the batch.
    """
    from blf_mujoco import metrics as metrics_mod
    from blf_mujoco import runner, scenario
    from blf_mujoco.plugins import load_plugin
    from blf_mujoco.recording import NullSink

    for spec in plugin_specs:
        load_plugin(spec)
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        _remove_stale_temps(run_dir)
        for name in ("error.json", "metrics.json", "timeseries.npz"):  # an earlier, stale result
            (run_dir / name).unlink(missing_ok=True)
        outputs.write_json(run_dir / "params.json", params)
    except OSError as exc:
        raise outputs.output_error(run_dir, exc) from None
    kill = os.environ.get(TEST_KILL_ENV)
    if kill and kill in [f"{k}={v}" for k, v in params.get("label", {}).items()]:  # test-only: see TEST_KILL_ENV
        os.kill(os.getpid(), getattr(signal, "SIGKILL", signal.SIGTERM))
    outputs.write_atomic(run_dir / "scenario.toml", scenario.needs_line(plugin_specs) + toml_text)
    try:
        scn = scenario.load_table(scenario.parse_toml(toml_text, source), None, source)
        setup = runner.build(scenario.resolve(scn))
    except ScenarioError as exc:
        error = {"status": exc.status, "error": f"{exc.key}: {exc.message}" if exc.key else exc.message}
        outputs.write_json(run_dir / "error.json", error)
        return error
    result = runner.simulate(setup, sink=None if keep_timeseries else NullSink())  # metrics only
    if keep_timeseries:
        import numpy as np

        with outputs.atomic_path(run_dir / "timeseries.npz") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **result.series)
    m = metrics_mod.jsonable(result.metrics)
    outputs.write_json(run_dir / "metrics.json", m)
    return {"status": m["status"], "metrics": m}
