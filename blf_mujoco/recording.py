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

import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from blf_mujoco.views import LOOP_SIGNALS

#: Largest preview kept for the plots (bytes).
PREVIEW_BYTES = 8 * 2**20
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
    """The kept rows in memory (raw record rows, one copy per block); :meth:`finish` splits them
    into columns."""

    def __init__(self, layout: Layout, drop: set[str]):
        self.layout, self.drop = layout, drop
        self._blocks: list[np.ndarray] = []

    def append(self, rows: np.ndarray) -> None:
        self._blocks.append(rows)

    def finish(self, extra: dict[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        rows = np.concatenate(self._blocks) if self._blocks else np.zeros((0, self.layout.width))
        return split(rows, self.layout, self.drop)


def split(rows: np.ndarray, layout: Layout, drop=()) -> dict[str, np.ndarray]:
    """Record rows -> series: contiguous columns, counters as integers, ``drop`` left out."""
    out = {}
    for name, col in layout.columns(rows).items():
        if name in drop:
            continue
        out[name] = col.astype(np.int64) if name in COUNTERS else col
    return out


class NullSink:
    """Keeps no rows: the metrics only (a sweep point without ``keep_timeseries``)."""

    keeps_rows = False

    def __init__(self, layout: Layout | None = None, drop=()):
        self.layout = layout

    def bind(self, layout: Layout, drop: set[str]) -> None:
        self.layout = layout

    def append(self, rows: np.ndarray) -> None:
        pass

    def finish(self, extra: dict[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        return {}

    def abort(self) -> None:
        pass


class DiskSink:
    """The kept rows streamed to ``folder`` (raw record rows appended to one file, block by
    block); :meth:`finish` writes ``timeseries.npz`` (deflated, as ``numpy.savez_compressed``)
    from it one column and one chunk at a time, and removes it. The series are then read lazily
    from the archive."""

    _CHUNK = 1 << 16  # rows per read when the archive is written

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.layout = None
        self.drop: set[str] = set()
        self._raw = self.folder / ".rows.raw"
        self._file = None
        self.rows = 0

    def bind(self, layout: Layout, drop: set[str]) -> None:
        self.layout, self.drop = layout, drop

    def append(self, rows: np.ndarray) -> None:
        if self._file is None:
            self._file = open(self._raw, "wb")  # noqa: SIM115 - closed in finish/abort
        self._file.write(np.ascontiguousarray(rows).tobytes())
        self.rows += len(rows)

    def finish(self, extra: dict[str, np.ndarray]) -> Mapping[str, np.ndarray]:
        if self._file is not None:
            self._file.close()
        width = self.layout.width
        names = [name for name in self.layout.slices if name not in self.drop]
        # One pass over the rows with plain reads (nothing mapped: memory stays one chunk), each
        # column appended to a file of its own; then each of those streamed into the archive.
        parts = {name: open(self.folder / f".{name}.col", "wb") for name in names}  # noqa: SIM115
        try:
            if self.rows:
                with open(self._raw, "rb") as src:
                    while chunk := src.read(self._CHUNK * width * 8):
                        rows = np.frombuffer(chunk, dtype=np.float64).reshape(-1, width)
                        for name in names:
                            col = rows[:, self.layout.slices[name]]
                            col = col.astype(np.int64) if name in COUNTERS else col
                            parts[name].write(np.ascontiguousarray(col).tobytes())
        finally:
            for f in parts.values():
                f.close()
        self._raw.unlink(missing_ok=True)
        path = self.folder / "timeseries.npz"
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for name, x in extra.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asarray(x), allow_pickle=False)
            for name in names:
                sl = self.layout.slices[name]
                integer = name in COUNTERS
                tail = () if isinstance(sl, int) else (sl.stop - sl.start,)
                header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.int64 if integer else np.float64)),
                          "fortran_order": False, "shape": (self.rows,) + tail}
                col_path = self.folder / f".{name}.col"
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f, open(col_path, "rb") as src:
                    np.lib.format.write_array_header_2_0(f, header)
                    while chunk := src.read(1 << 22):
                        f.write(chunk)
                col_path.unlink()
        return np.load(path)

    def abort(self) -> None:
        if self._file is not None:
            self._file.close()


# ------------------------------------------------------------------------------------ recorder
class Recorder:
    """Takes the loop's blocks: metrics over every row, the kept rows to a sink, a preview."""

    def __init__(self, layout: Layout, accumulator, sink, every: int = 1, drop: tuple[str, ...] = ()):
        self.layout = layout
        self.width = layout.width
        self.accumulator = accumulator
        self.drop = set(drop)  # columns not kept in the series (e.g. an all-zero disturbance)
        self.sink = sink if sink is not None else MemorySink(layout, self.drop)
        if isinstance(self.sink, MemorySink):
            self.sink.layout, self.sink.drop = layout, self.drop
        else:
            self.sink.bind(layout, self.drop)
        self.every = int(every)
        self.rows_seen = 0
        self.rows_kept = 0
        self._preview: list[np.ndarray] = []
        self._preview_stride = 1
        self._preview_rows = 0
        self._preview_size = 0
        self._preview_cap = max(2048, PREVIEW_BYTES // (8 * layout.width))
        self._last: np.ndarray | None = None

    @property
    def takes_rows(self) -> bool:
        """Whether :meth:`consume` would keep every row it is given (then a caller may hand its
        block over, ``owned``, instead of having it copied)."""
        return self.every == 1 and getattr(self.sink, "keeps_rows", True)

    def consume(self, rows: np.ndarray, k0: int, last: bool, owned: bool = False) -> None:
        """Rows of the periods k0 .. k0 + len(rows) - 1; ``last``: the run ends with them.
        ``owned``: the caller hands ``rows`` over (it writes no more into them), so they are kept
        without a copy."""
        m = len(rows)
        if not m:
            return
        self.accumulator.update(rows)
        if not getattr(self.sink, "keeps_rows", True):
            kept = rows[:0]
        elif self.every == 1:
            kept = rows if owned else rows.copy()
        else:
            keep = (k0 + np.arange(m)) % self.every == 0
            if last:
                keep[-1] = True
            kept = rows[keep]
        if len(kept) and getattr(self.sink, "keeps_rows", True):
            self.sink.append(kept)
            self._add_preview(kept)
        self.rows_seen += m
        self.rows_kept += len(kept)

    def _add_preview(self, kept: np.ndarray) -> None:
        count = len(kept)
        if isinstance(self.sink, MemorySink):
            # The sink holds every kept row: only the stride is followed here (the preview holds
            # kept row g where g % stride == 0, so ceil(rows / stride) of them), and
            # :meth:`preview` takes those rows from the sink's blocks: the same rows, no copies.
            self._preview_rows += count
            self._preview_size = -(-self._preview_rows // self._preview_stride)
            if self._preview_size > self._preview_cap:  # halve: keep every other row
                self._preview_stride *= 2
                self._preview_size = -(-self._preview_rows // self._preview_stride)
            self._last = kept[-1:]
            return
        if self._preview_stride == 1:
            part = kept  # held, not copied (the sink holds the same rows)
        else:
            part = kept[(self._preview_rows + np.arange(count)) % self._preview_stride == 0]
        self._preview.append(part)
        self._preview_rows += count
        self._preview_size += len(part)
        if self._preview_size > self._preview_cap:  # halve: keep every other row
            self._preview_stride *= 2
            self._preview = [np.concatenate(self._preview)[::2].copy()]
            self._preview_size = len(self._preview[0])
        self._last = kept[-1:]  # the run's last row is always shown

    def preview(self) -> dict[str, np.ndarray]:
        """A bounded subset of the kept rows (the plots), always with the last row."""
        parts = self._preview
        if isinstance(self.sink, MemorySink):
            parts, g0, stride = [], 0, self._preview_stride
            for block in self.sink._blocks:
                parts.append(block[(-g0) % stride::stride])
                g0 += len(block)
        if not self._preview_rows:
            return split(np.zeros((0, self.width)), self.layout, self.drop)
        rows = np.concatenate(parts)
        if rows[-1, 0] != self._last[0, 0]:
            rows = np.concatenate([rows, self._last])
        return split(rows, self.layout, self.drop)


class Observer:
    """Called every ``every`` control periods, after the step (e.g. a video recorder).

    ``__call__(k, t, setup)`` runs after control period k has been applied, i.e. with the plant at
    time t = (k + 1) dt. Observers must not change the plant or the controller. ``close()`` is
    called once when the run ends (ok, breached, diverged or rejected); ``abort()``, where an
    observer defines it, instead when the run raised (then it should leave nothing behind).
    """

    every: int = 1

    def __call__(self, k: int, t: float, setup) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass
