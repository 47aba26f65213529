"""Running a batch's points: the local process pool (supervised: a dead worker's points rerun
alone to find the one that killed it, the workers ended with the batch) or a Dask cluster."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from blf_mujoco import outputs
from blf_mujoco.batch.points import _remove_stale_temps
from blf_mujoco.errors import ScenarioError


class Batch(Protocol):
    """What an executor needs of the batch it runs (:class:`blf_mujoco.batch.stream.Batch`, which
    imports this module, not the other way round): submit a point, its row, a failed point's row."""

    make_row: Callable[[Any, dict], dict]

    def submit(self, ex: Any, item: tuple) -> Any: ...
    def failed(self, item: tuple, reason: str, detail: str | None = None) -> dict: ...


class _InOrder(Protocol):
    """Where an executor puts each point's row by the point's index (``batch.stream._InOrder``)."""

    def put(self, index: int, row: dict | None) -> None: ...

#: Seconds to wait for a Dask scheduler before giving up (``--address``).
DASK_CONNECT_TIMEOUT_S = 5.0


# ------------------------------------------------------------------------------- executors
class Executor:
    """Runs a batch's points: the local process pool (at most 2 x ``workers`` points in flight,
    recreated when a worker dies) or a Dask cluster's executor. SIGTERM is handled like Ctrl-C
    (pending points cancelled, the workers ended, exit 130); the local workers also end by
    themselves when the batch process dies, even by SIGKILL."""

    def __init__(self, kind: str, workers: int | None = None, address: str | None = None, allow_more: bool = False,
                 keep_pool: bool = False):
        if kind not in ("local", "dask"):
            raise ScenarioError("--executor", kind, "must be 'local' or 'dask'")
        self.kind = kind
        self.workers = check_workers(workers, allow_more) or (os.cpu_count() or 1)
        self.client = connect_dask(address) if kind == "dask" else None
        self.pools: list[ProcessPoolExecutor] = []
        #: keep the local pool from one :meth:`run` to the next (ended by :meth:`close`): for many short
        #: batches (tune's rounds), whose workers would otherwise start, import and compile each time
        self.keep_pool = keep_pool
        self._kept: ProcessPoolExecutor | None = None

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._kept is not None:
            kept, self._kept = self._kept, None
            if kept in self.pools:
                self._end_pool(kept, kill=False)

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
        ex = self._kept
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
                ex = self._kept = None
                self._isolate(suspects, batch, order)
            if ex is not None and self.keep_pool:
                self._kept = ex
            elif ex is not None:
                self._end_pool(ex, kill=False)
        except BaseException:  # Ctrl-C, SIGTERM, a full disk, or a bug: end every worker now
            self._kept = None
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
