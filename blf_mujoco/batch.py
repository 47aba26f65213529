"""Batches of runs: the machinery that sweeps (:mod:`blf_mujoco.sweep`) and benchmarks
(:mod:`blf_mujoco.benchmark`) share.

A batch is a stream of *points*, each a label (the values that name it in the results: a sweep's
swept keys, or a benchmark's arm, condition, controller and seed) and a scenario. The batch

1. takes its folder (:func:`blf_mujoco.outputs.claim_folder`: new, empty, or its own; the lock
   ``DIR/.lock`` while it runs, :func:`lock`);
2. prepares the points one at a time as they are submitted (:meth:`Batch.prepare`: the scenario
   loaded, resolved and fingerprinted in this process), so that memory and the time before the
   first run do not depend on the number of points;
3. runs each point that has no valid result yet through one function, :func:`run_point`, on a
   local process pool or a Dask cluster (:class:`Executor`), at most 2 x workers in flight;
4. writes one row per point, in the points' order, to ``results.csv`` (streamed to a hidden file
   and put in place whole at the end).

A point's folder ``DIR/runs/<key>/`` holds ``params.json`` (its label and fingerprint),
``scenario.toml`` (the resolved scenario it ran, rerunnable with ``blf-mujoco run``) and, once
finished, ``metrics.json`` (written last; an invalid point writes ``error.json``). Every file goes
through :func:`blf_mujoco.outputs.write_atomic`.

**Resume.** A point is reused only when its folder's fingerprint equals the current one: the hash of
its resolved scenario, of the content of every file the scenario names (a reference table, an arm
file), of the package's own code and data files, of the ``--plugin`` modules and of the MuJoCo and
NumPy versions (:func:`fingerprint`). Anything else is rerun, and the summary counts and names
what was stale (``stale``, ``stale_reasons``). A corrupt ``metrics.json`` is rerun too.

**Size.** At most :data:`MAX_POINTS` points unless asked (``--yes``); the count and an estimate of
the wall time are printed before the first run.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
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

#: Seconds to wait for a Dask scheduler before giving up (``--address``).
DASK_CONNECT_TIMEOUT_S = 5.0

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

    root = Path(__file__).resolve().parent
    h = hashlib.sha256(f"{__version__} mujoco {mujoco.__version__} numpy {np.__version__}".encode())
    for p in sorted(root.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".nbi", ".nbc"):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    # The shipped models and scenarios (top-level folders in a checkout, package data in a wheel).
    from blf_mujoco import arms, scenario

    for folder in {Path(arms.MODELS_DIR).resolve(), Path(scenario.SCENARIOS_DIR).resolve()}:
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
    outputs.write_atomic(run_dir / "scenario.toml", toml_text)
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


# ------------------------------------------------------------------------------- the batch
@dataclass
class Prepared:
    """A point ready to run (or already decided): its row label, its folder key, what to run."""

    index: int
    label: dict[str, Any]
    key: str  # the folder name under runs/
    toml: str | None = None  # the resolved scenario (None: invalid here)
    source: str = ""
    fingerprint: dict | None = None
    error: str | None = None  # invalid for its values, found in this process
    status: str = "invalid"


@dataclass
class Counts:
    points: int = 0  # points taken from the stream
    distinct: int = 0  # rows (repeated identical points make one)
    resumed: int = 0  # results reused
    ran: int = 0  # points run now
    stale: int = 0  # stored results not reused (another fingerprint, or corrupt)
    stale_reasons: dict[str, int] = field(default_factory=dict)


class Batch:
    """One sweep or benchmark run (or resumed) into ``out``.

    ``make_row(prepared, result) -> dict`` builds a results row from a point's label and its
    result (``{"status", "metrics"}`` or ``{"status", "error"}``); ``on_row(row)`` sees each row as
    it is decided, in the points' order."""

    def __init__(self, out: Path, kind: str, name: str, source: str, make_row: Callable[[Prepared, dict], dict],
                 keep_timeseries: bool = False, label_in_key: bool = False):
        self.out = Path(out)
        self.kind, self.name, self.source = kind, name, source
        self.make_row = make_row
        self.keep_timeseries = keep_timeseries
        self.label_in_key = label_in_key
        self.counts = Counts()
        from blf_mujoco.plugins import loaded_plugins

        self.plugins = tuple(loaded_plugins())

    # -- preparing
    def prepare(self, index: int, label: dict, scn_or_error, source: str) -> Prepared:
        """A point from its loaded scenario (or the ScenarioError it raised when loaded): resolved
        here, keyed and fingerprinted."""
        from blf_mujoco import scenario

        lab = json.dumps(label, sort_keys=True, default=str) if self.label_in_key else ""
        if isinstance(scn_or_error, ScenarioError):
            exc = scn_or_error
            return Prepared(index, label, _sha((lab + "\n" + source + exc.message).encode())[:16],
                            error=f"{exc.key}: {exc.message}" if exc.key else exc.message, status=exc.status)
        try:
            res = scenario.resolve(scn_or_error)
        except ScenarioError as exc:
            return Prepared(index, label, _sha((lab + "\n" + source + exc.message).encode())[:16],
                            error=f"{exc.key}: {exc.message}" if exc.key else exc.message, status=exc.status)
        d = res.to_dict()
        text = scenario.to_toml(d)
        fp = fingerprint(text, d, self.plugins)
        key = _sha((lab + "\n" + text).encode())[:16]
        return Prepared(index, label, key, toml=text, source=source, fingerprint=fp)

    # -- resuming
    def stored(self, p: Prepared) -> dict | None:
        """The stored result of a point if it can be reused (the same fingerprint), else None."""
        run_dir = self.out / "runs" / p.key
        params = read_json(run_dir / "params.json")
        if params is None:
            return None
        old = params.get("fingerprint") if isinstance(params, dict) else None
        if not isinstance(old, dict) or old.get("key") != p.fingerprint["key"]:
            self._stale(stale_reason(old, p.fingerprint))
            return None
        if (run_dir / "metrics.json").exists():
            m = read_json(run_dir / "metrics.json")
            if _metrics_ok(m):
                return {"status": m["status"], "metrics": m}
            self._stale("metrics.json corrupt")
            return None
        err = read_json(run_dir / "error.json")
        if isinstance(err, dict) and err.get("status") in ("invalid", "outside_domain") and "error" in err:
            return {"status": err["status"], "error": err["error"]}
        return None  # not finished, or failed (a worker died): run it

    def _stale(self, reason: str) -> None:
        self.counts.stale += 1
        self.counts.stale_reasons[reason] = self.counts.stale_reasons.get(reason, 0) + 1

    # -- running
    def run(self, points: Iterator[Prepared], executor: Executor, on_row: Callable[[dict], None]) -> Path:
        """Run or resume every point; rows to ``results.csv`` (whole, at the end) and ``on_row``."""
        rows_path = self.out / "results.csv"
        order = _InOrder(on_row)
        with outputs.atomic_path(self.out / ".rows.jsonl") as tmp_rows:
            with open(tmp_rows, "w", encoding="utf-8") as sink:
                def emit(row: dict) -> None:
                    sink.write(json.dumps(row, default=str) + "\n")
                    order.on_row(row)

                order.emit = emit
                executor.run(self._todo(points, order), self, order)
            _jsonl_to_csv(tmp_rows, rows_path)
        return rows_path

    def _todo(self, points: Iterator[Prepared], order: _InOrder) -> Iterator[tuple[Prepared, Path, dict]]:
        """The points to run; the others (invalid, resumed, repeated) decided on the way."""
        seen: set[str] = set()
        for p in points:
            self.counts.points += 1
            if p.key in seen:  # the same resolved scenario twice (a repeated grid value): one row
                order.skip(p.index)
                continue
            seen.add(p.key)
            self.counts.distinct += 1
            if p.toml is None:
                order.put(p.index, self.make_row(p, {"status": p.status, "error": p.error}))
                continue
            old = self.stored(p)
            if old is not None:
                self.counts.resumed += 1
                order.put(p.index, self.make_row(p, old))
                continue
            self.counts.ran += 1
            params = {"label": p.label, "fingerprint": p.fingerprint, "blf_mujoco": _version()}
            yield p, self.out / "runs" / p.key, params

    def submit(self, ex, item):
        p, run_dir, params = item
        return ex.submit(run_point, str(run_dir), p.toml, p.source, params, self.keep_timeseries, self.plugins)

    def failed(self, item, reason: str, detail: str | None = None) -> dict:
        p, run_dir, _ = item
        error = {"status": "failed", "error": reason}
        if detail:
            error["detail"] = detail
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            outputs.write_json(run_dir / "error.json", error)
        except outputs.OutputError:
            raise
        except OSError as exc:
            raise outputs.output_error(run_dir, exc) from None
        return self.make_row(p, {"status": "failed", "error": reason})


def _version() -> str:
    from blf_mujoco import __version__

    return __version__


class _InOrder:
    """Rows arrive in any order; they leave (``emit``) in the points' order."""

    def __init__(self, on_row: Callable[[dict], None]):
        self.on_row = on_row
        self.emit: Callable[[dict], None] = on_row
        self.next = 0
        self.waiting: dict[int, dict | None] = {}

    def put(self, index: int, row: dict | None) -> None:
        self.waiting[index] = row
        while self.next in self.waiting:
            r = self.waiting.pop(self.next)
            if r is not None:
                self.emit(r)
            self.next += 1

    def skip(self, index: int) -> None:
        self.put(index, None)


def _jsonl_to_csv(src: Path, dst: Path) -> None:
    """The rows (one JSON object a line) as a CSV whose columns are every key, in first-seen order:
    two passes over the file, one row in memory at a time."""
    keys: dict[str, None] = {}
    with open(src, encoding="utf-8") as fh:
        for line in fh:
            for k in json.loads(line):
                keys.setdefault(k, None)
    with outputs.atomic_path(dst) as tmp, open(tmp, "w", newline="", encoding="utf-8") as out, \
            open(src, encoding="utf-8") as fh:
        w = csv.DictWriter(out, fieldnames=list(keys))
        w.writeheader()
        for line in fh:
            w.writerow({k: ("" if v is None else v) for k, v in json.loads(line).items()})


def read_rows(path: Path) -> Iterator[dict]:
    """The rows of a results.csv (strings as written; empty cells are None)."""
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            yield {k: (None if v == "" else v) for k, v in r.items()}


# ------------------------------------------------------------------------------- executors
class Executor:
    """Runs a batch's points: the local process pool (at most 2 x ``workers`` points in flight,
    recreated when a worker dies) or a Dask cluster's executor. SIGTERM is handled like Ctrl-C
    (pending points cancelled, the workers ended, exit 130); the local workers also end by
    themselves when the batch process dies, even by SIGKILL."""

    def __init__(self, kind: str, workers: int | None = None, address: str | None = None, allow_more: bool = False):
        if kind not in ("local", "dask"):
            raise ScenarioError("--executor", kind, "must be 'local' or 'dask'")
        self.kind = kind
        self.workers = check_workers(workers, allow_more) or (os.cpu_count() or 1)
        self.client = connect_dask(address) if kind == "dask" else None
        self.pools: list[ProcessPoolExecutor] = []

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def run(self, todo: Iterator, batch: Batch, order: _InOrder) -> None:
        handled = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _on_sigterm) if handled else None
        try:
            if self.kind == "dask":
                self._run_dask(todo, batch, order)
            else:
                self._run_local(todo, batch, order)
        finally:
            if handled:
                signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)

    # -- results
    @staticmethod
    def _row(batch: Batch, item, result: dict) -> dict:
        return batch.make_row(item[0], result)

    def _raised(self, batch: Batch, item, exc: BaseException) -> dict:
        if isinstance(exc, outputs.OutputError):  # a full disk: the batch stops, one line
            raise exc
        why = (str(exc).strip().splitlines() or [""])[0]
        cause = exc.__cause__  # a process pool puts the worker's traceback here
        return batch.failed(item, f"{type(exc).__name__}: {why}" if why else type(exc).__name__,
                            str(cause) if cause is not None else None)

    # -- local
    def _new_pool(self, n: int) -> ProcessPoolExecutor:
        ex = _local_pool(n)
        self.pools.append(ex)
        return ex

    def _end_pool(self, ex: ProcessPoolExecutor, kill: bool) -> None:
        if kill:
            _kill_pool(ex)
        else:
            ex.shutdown(wait=True)
        self.pools.remove(ex)

    def _run_local(self, todo: Iterator, batch: Batch, order: _InOrder) -> None:
        workers = self.workers
        todo = iter(todo)
        ex = None
        pending: dict = {}
        try:
            exhausted = False
            while True:
                while not exhausted and len(pending) < 2 * workers:  # one queued behind each running point
                    item = next(todo, None)
                    if item is None:
                        exhausted = True
                        break
                    if ex is None:
                        ex = self._new_pool(workers)
                    pending[batch.submit(ex, item)] = item
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                suspects = self._collect(done, pending, batch, order)
                if suspects is None:
                    continue
                # A worker died and took the pool down: every point then in flight failed with it.
                rest, _ = wait(pending, timeout=60)
                suspects += self._collect(rest, pending, batch, order) or []
                suspects += list(pending.values())
                pending.clear()
                self._end_pool(ex, kill=True)
                ex = None
                self._isolate(suspects, batch, order)
            if ex is not None:
                self._end_pool(ex, kill=False)
        except BaseException:  # Ctrl-C, SIGTERM, a full disk, or a bug: end every worker now
            for p in list(self.pools):
                self._end_pool(p, kill=True)
            for item in pending.values():  # what the ended workers were writing
                _remove_stale_temps(item[1])
            raise

    def _collect(self, done, pending: dict, batch: Batch, order: _InOrder) -> list | None:
        """Rows of finished futures; the items whose pool broke (None if none did)."""
        broken = None
        for fut in done:
            item = pending.pop(fut)
            try:
                r = fut.result()
            except BrokenProcessPool:
                broken = (broken or []) + [item]
                continue
            except Exception as exc:  # noqa: BLE001  (the point's own error: a failed row, not a crash)
                order.put(item[0].index, self._raised(batch, item, exc))
                continue
            order.put(item[0].index, self._row(batch, item, r))
        return broken

    def _isolate(self, suspects: list, batch: Batch, order: _InOrder) -> None:
        """Rerun the points that were in flight when a worker died, each alone in a one-worker pool
        (up to ``workers`` at once): the one whose own worker dies again is the one that failed."""
        queue = deque(suspects)
        running: dict = {}
        try:
            self._isolate_loop(queue, running, batch, order)
        except BaseException:
            for p in list(self.pools):
                self._end_pool(p, kill=True)
            for item, _, _ in running.values():
                _remove_stale_temps(item[1])
            raise

    def _isolate_loop(self, queue: deque, running: dict, batch: Batch, order: _InOrder) -> None:
        while queue or running:
            while queue and len(running) < self.workers:
                item = queue.popleft()
                ex = self._new_pool(1)
                fut = batch.submit(ex, item)
                running[fut] = (item, ex, _pool_processes(ex))
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                item, ex, procs = running.pop(fut)
                try:
                    r = fut.result()
                except BrokenProcessPool:
                    self._end_pool(ex, kill=True)
                    order.put(item[0].index, batch.failed(item, _death_reason(procs)))
                    continue
                except Exception as exc:  # noqa: BLE001
                    self._end_pool(ex, kill=False)
                    order.put(item[0].index, self._raised(batch, item, exc))
                    continue
                self._end_pool(ex, kill=False)
                order.put(item[0].index, self._row(batch, item, r))

    # -- Dask
    def _run_dask(self, todo: Iterator, batch: Batch, order: _InOrder) -> None:
        ex = self.client.get_executor()
        todo = iter(todo)
        pending: dict = {}
        limit = 4 * max(1, len(self.client.scheduler_info().get("workers", {})) or self.workers)
        try:
            exhausted = False
            while True:
                while not exhausted and len(pending) < limit:
                    item = next(todo, None)
                    if item is None:
                        exhausted = True
                        break
                    pending[batch.submit(ex, item)] = item
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    item = pending.pop(fut)
                    try:
                        r = fut.result()
                    except Exception as exc:  # noqa: BLE001  (KilledWorker included)
                        order.put(item[0].index, self._raised(batch, item, exc))
                        continue
                    order.put(item[0].index, self._row(batch, item, r))
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


class Interrupted(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that the same clean-up runs (the CLI exits 130)."""


def _on_sigterm(signum, frame):  # noqa: ARG001
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    raise Interrupted("SIGTERM")


def check_workers(workers: int | None, allow_more: bool = False) -> int | None:
    """``--workers``: an integer >= 1, at most the machine's cores (unless ``allow_more``)."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ScenarioError("--workers", "", f"must be an integer >= 1 (got {workers!r})")
    cores = os.cpu_count() or 1
    if workers > cores and not allow_more:
        raise ScenarioError("--workers", "", f"{workers} is more than this machine's {cores} cores: each worker "
                                             f"runs one simulation flat out (give --yes to oversubscribe)")
    return workers


def connect_dask(address: str | None):
    try:
        from distributed import Client
    except ImportError:
        raise ScenarioError("--executor", "dask", "needs the 'distributed' package "
                            "(pip install -e \".[cluster]\")") from None
    if not address:
        raise ScenarioError("--executor", "dask", "needs --address tcp://scheduler:port")
    try:
        return Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except Exception as exc:  # noqa: BLE001  (OSError on timeout, ValueError on a bad address, ...)
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ScenarioError("--address", address, f"cannot connect to the Dask scheduler: {why}") from None


# ------------------------------------------------------------------------------ local workers
def _watch_parent(parent_pid: int, period_s: float = 0.5) -> None:
    while True:
        time.sleep(period_s)
        if os.getppid() != parent_pid:  # re-parented: the batch process is gone
            os._exit(1)


def _worker_init(parent_pid: int) -> None:
    """Pool initializer: a worker ends when the batch process ends, however it ends.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``, so the kernel kills the worker when the parent
    dies, even by SIGKILL; everywhere: a daemon thread that exits when the parent pid changes.
    Ctrl-C is ignored here: the parent cancels the pending points and ends the workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(ctypes.c_int(1), ctypes.c_ulong(int(signal.SIGKILL)),  # 1: PR_SET_PDEATHSIG
                       ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))
        except (OSError, AttributeError):
            pass  # the thread below still ends the worker
    if os.getppid() != parent_pid:  # the parent died before the above
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                     name="blf-batch-parent-watch").start()


def _local_pool(workers: int) -> ProcessPoolExecutor:
    import multiprocessing

    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))


def _pool_processes(ex: ProcessPoolExecutor) -> list:
    return list((getattr(ex, "_processes", None) or {}).values())  # private, read defensively


def _kill_pool(ex: ProcessPoolExecutor) -> None:
    """Shut a pool down now: pending points cancelled, running ones ended (their folders have no
    metrics.json, so a restart reruns them)."""
    procs = _pool_processes(ex)
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)


#: Seconds :func:`_death_reason` waits for the exit codes of a broken pool's workers.
_EXIT_CODE_WAIT_S = 10.0


def _death_reason(procs: list) -> str:
    # The pool reports a broken future as soon as a worker's sentinel closes, which is before the
    # kernel has its exit status ready, and its own thread reaps the workers concurrently (a
    # waitpid that loses that race sees ECHILD, and exitcode stays None until the winner stores
    # it): so wait, sleeping, until every worker's exit code is known (they are dead or being
    # terminated by now: _end_pool ran), at most _EXIT_CODE_WAIT_S.
    deadline = time.monotonic() + _EXIT_CODE_WAIT_S
    for p in procs:
        p.join(timeout=max(0.0, deadline - time.monotonic()))
        while p.exitcode is None and time.monotonic() < deadline:
            time.sleep(0.01)
    codes = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
    if codes and codes[0] < 0:
        try:
            name = signal.Signals(-codes[0]).name
        except ValueError:
            name = f"signal {-codes[0]}"
        how = f"was killed by {name}" + (" (out of memory?)" if name == "SIGKILL" else "")
    elif codes:
        how = f"exited with code {codes[0]}"
    else:
        how = "died"
    return f"its worker process {how} while running it"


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
