"""Recording a run: blocks of rows from the loop, metrics accumulated online, series kept in
memory or streamed to disk, and the observer interface.

The loop (:mod:`blf_mujoco.loop`) writes every control period into a fixed block buffer; each
full block (and the last, partial one) goes to :meth:`Recorder.consume`, which

- accumulates the metrics over *every* period (:class:`blf_mujoco.metrics.Accumulator`),
- keeps every ``output.record_every``-th row (and always the run's last row: a breach, a
  divergence, the end) for the time series, in a sink: :class:`MemorySink` (arrays returned to the
  caller) or :class:`DiskSink` (one raw file per column, appended block by block, turned into
  ``timeseries.npz`` at the end without loading a column whole),
- keeps a bounded preview of the kept rows for the plots (every row while it fits in
  ``PREVIEW_BYTES``; beyond that every 2nd, 4th, ... row).

So the memory a run needs does not depend on its horizon when it streams to disk.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from blf_mujoco.loop import LOOP_SIGNALS

#: Largest preview kept for the plots (bytes).
PREVIEW_BYTES = 32 * 2**20
#: Integer columns (counters from the approximator).
COUNTERS = ("n_active", "n_fields")


class Layout:
    """Columns of a record row: t, the loop's signals, the controller's signals, the counters."""

    def __init__(self, n: int, controller_signals: tuple[str, ...]):
        clash = sorted(set(controller_signals) & (set(LOOP_SIGNALS) | {"t", *COUNTERS}))
        if clash:
            raise ValueError(f"controller signal names {clash} clash with the loop's own columns")
        self.n = n
        self.names = ("t",) + LOOP_SIGNALS + tuple(controller_signals) + COUNTERS
        self.slices: dict[str, slice | int] = {"t": 0}
        j = 1
        for name in LOOP_SIGNALS + tuple(controller_signals):
            self.slices[name] = slice(j, j + n)
            j += n
        for name in COUNTERS:
            self.slices[name] = j
            j += 1
        self.width = j

    def columns(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """A (m, width) block by column, each contiguous: (m,) for t and the counters (float),
        (m, n) otherwise."""
        return {name: np.ascontiguousarray(rows[:, sl]) for name, sl in self.slices.items()}


# ---------------------------------------------------------------------------------------- sinks
class MemorySink:
    """The kept rows in memory; :meth:`finish` returns them as arrays."""

    def __init__(self):
        self._parts: dict[str, list[np.ndarray]] = {}

    def append(self, cols: dict[str, np.ndarray]) -> None:
        for name, x in cols.items():  # the recorder's columns are fresh arrays: kept as they are
            self._parts.setdefault(name, []).append(x)

    def finish(self, extra: dict[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        return {name: np.concatenate(parts) for name, parts in self._parts.items()}


class DiskSink:
    """The kept rows streamed to ``folder``: one raw file per column, appended block by block;
    :meth:`finish` writes ``timeseries.npz`` (deflated, as ``numpy.savez_compressed``) from them one
    column at a time and removes them. The series are then read lazily from the archive."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._meta: dict[str, tuple[np.dtype, tuple[int, ...]]] = {}
        self._files: dict[str, object] = {}
        self.rows = 0

    def append(self, cols: dict[str, np.ndarray]) -> None:
        for name, x in cols.items():
            x = np.ascontiguousarray(x)
            if name not in self._files:
                self._meta[name] = (x.dtype, x.shape[1:])
                self._files[name] = open(self.folder / f".{name}.col", "wb")  # noqa: SIM115
            self._files[name].write(x.tobytes())
        if cols:
            self.rows += len(next(iter(cols.values())))

    def finish(self, extra: dict[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        for f in self._files.values():
            f.close()
        path = self.folder / "timeseries.npz"
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for name, x in extra.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asarray(x), allow_pickle=False)
            for name, (dtype, tail) in self._meta.items():
                raw = self.folder / f".{name}.col"
                count = os.path.getsize(raw) // (dtype.itemsize * int(np.prod(tail, dtype=np.int64)) or 1)
                header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                          "shape": (int(count),) + tuple(tail)}
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f, open(raw, "rb") as src:
                    np.lib.format.write_array_header_2_0(f, header)
                    while chunk := src.read(1 << 22):
                        f.write(chunk)
                raw.unlink()
        return np.load(path)

    def abort(self) -> None:
        for f in self._files.values():
            f.close()


# ------------------------------------------------------------------------------------ recorder
class Recorder:
    """Takes the loop's blocks: metrics over every row, the kept rows to a sink, a preview."""

    def __init__(self, layout: Layout, accumulator, sink, every: int = 1,
                 drop: tuple[str, ...] = ()):
        self.layout = layout
        self.width = layout.width
        self.accumulator = accumulator
        self.sink = sink
        self.every = int(every)
        self.drop = set(drop)  # columns not kept in the series (e.g. an all-zero disturbance)
        self.rows_seen = 0
        self.rows_kept = 0
        self._preview: dict[str, list[np.ndarray]] = {}
        self._preview_stride = 1
        self._preview_rows = 0
        self._preview_cap = max(2048, PREVIEW_BYTES // (8 * layout.width))
        self._last: dict[str, np.ndarray] | None = None

    def _kept(self, cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for name, x in cols.items():
            if name in self.drop:
                continue
            out[name] = x.astype(np.int64) if name in COUNTERS else x
        return out

    def consume(self, rows: np.ndarray, k0: int, last: bool) -> None:
        """Rows of the periods k0 .. k0 + len(rows) - 1; ``last``: the run ends with them."""
        m = len(rows)
        cols = self.layout.columns(rows)
        if m:
            self.accumulator.update(cols)
        if self.every == 1:
            keep = np.ones(m, dtype=bool)
            kept = self._kept(cols)
        else:
            keep = (k0 + np.arange(m)) % self.every == 0
            if last and m:
                keep[-1] = True
            kept = self._kept({name: x[keep] for name, x in cols.items()})
        if m and keep.any():
            self.sink.append(kept)
            self._add_preview(kept)
        self.rows_seen += m
        self.rows_kept += int(keep.sum())

    def _add_preview(self, kept: dict[str, np.ndarray]) -> None:
        count = len(kept["t"])
        if self._preview_stride == 1:  # the kept arrays are fresh: held, not copied
            for name, x in kept.items():
                self._preview.setdefault(name, []).append(x)
        else:
            sel = (self._preview_rows + np.arange(count)) % self._preview_stride == 0
            for name, x in kept.items():
                self._preview.setdefault(name, []).append(x[sel])
        self._preview_rows += count
        self._preview_size = getattr(self, "_preview_size", 0) + len(self._preview["t"][-1])
        if self._preview_size > self._preview_cap:  # halve: keep every other row
            self._preview_stride *= 2
            for name, parts in self._preview.items():
                self._preview[name] = [np.concatenate(parts)[::2].copy()]
            self._preview_size = len(self._preview["t"][0])
        self._last = {name: x[-1:] for name, x in kept.items()}  # the run's last row is always shown

    def preview(self) -> dict[str, np.ndarray]:
        """A bounded subset of the kept rows (the plots), always with the last row."""
        out = {name: np.concatenate(parts) for name, parts in self._preview.items()}
        if self._last is not None and len(out.get("t", ())) and out["t"][-1] != self._last["t"][0]:
            out = {name: np.concatenate([x, self._last[name]]) for name, x in out.items()}
        return out


class Observer:
    """Called every ``every`` control periods, after the step (e.g. a video recorder).

    ``__call__(k, t, setup)`` runs after control period k has been applied, i.e. with the plant at
    time t = (k + 1) dt. Observers must not change the plant or the controller. ``close()`` is
    called once when the run ends, however it ends.
    """

    every: int = 1

    def __call__(self, k: int, t: float, setup) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass
