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

The package: :mod:`~blf_mujoco.batch.points` (fingerprints, :func:`run_point`),
:mod:`~blf_mujoco.batch.stream` (:class:`Batch`: prepare, resume, rows in order),
:mod:`~blf_mujoco.batch.pool` (:class:`Executor`: the supervised local pool, Dask) and
:mod:`~blf_mujoco.batch.command` (the lock, sizes, progress). The names below are its public face.
"""

from blf_mujoco.batch.command import check_size, cleanup, describe, lock, progress_bar, scenario_key_error
from blf_mujoco.batch.points import (
    MAX_POINTS,
    NO_METRICS,
    TEST_KILL_ENV,
    TUNING_SEED_BASE,
    code_identity,
    fingerprint,
    read_json,
    run_point,
    stale_reason,
)
from blf_mujoco.batch.pool import (
    DASK_CONNECT_TIMEOUT_S,
    Executor,
    Interrupted,
    _death_reason,
    _watch_parent,
    check_workers,
    connect_dask,
)
from blf_mujoco.batch.stream import Batch, Counts, Prepared, read_rows

__all__ = [
    "DASK_CONNECT_TIMEOUT_S", "MAX_POINTS", "NO_METRICS", "TEST_KILL_ENV", "TUNING_SEED_BASE", "Batch", "Counts", "Executor",
    "Interrupted", "Prepared", "_death_reason", "_watch_parent", "check_size", "check_workers", "cleanup",
    "code_identity", "connect_dask", "describe", "fingerprint", "lock", "progress_bar", "read_json",
    "read_rows", "run_point", "scenario_key_error", "stale_reason",
]
