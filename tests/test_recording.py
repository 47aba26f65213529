"""The recorder's preview and the loop's parameter change: the cheap forms give the numbers of the
plain ones."""

import numpy as np
import pytest

from blf_mujoco import kernels
from blf_mujoco.recording import DiskSink, Layout, MemorySink, Recorder


class _Sums:
    """The accumulator's interface (the metrics are not what is checked here)."""

    def update(self, rows):
        pass


def _blocks(layout, sizes, seed=0):
    rng = np.random.default_rng(seed)
    k = 0
    for m in sizes:
        rows = rng.standard_normal((m, layout.width))
        rows[:, 0] = (k + np.arange(m)) * 1e-3  # t
        k += m
        yield rows


@pytest.mark.parametrize("sizes", [[5], [4096] * 5 + [123], [4096, 1, 4096, 4096, 7, 4096, 4096, 4096]])
def test_the_preview_from_the_memory_sink_is_the_streamed_one(tmp_path, sizes):
    """A wide row (small preview cap: several halvings) kept in memory gives the same preview as
    the same rows streamed to disk (where the preview keeps its own copies)."""
    layout = Layout(7, tuple(f"s{i}" for i in range(60)))  # 1 + 73 * 7 + 2 columns: cap 2048 rows
    mem = Recorder(layout, _Sums(), MemorySink(layout, set()))
    disk = Recorder(layout, _Sums(), DiskSink(tmp_path))
    k = 0
    for i, rows in enumerate(_blocks(layout, sizes)):
        last = i == len(sizes) - 1
        mem.consume(rows, k, last, owned=True)
        disk.consume(rows, k, last)
        k += len(rows)
    a, b = mem.preview(), disk.preview()
    assert mem._preview_stride == disk._preview_stride
    assert len(sizes) == 1 or mem._preview_stride > 1, "the case does not halve"
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    disk.sink.abort()


def test_the_parameter_change_kernel_is_the_norms_and_copies():
    rng = np.random.default_rng(3)
    p = rng.standard_normal((200, 15, 7))
    prev = p + 1e-3 * rng.standard_normal(p.shape)
    want = (np.linalg.norm(p - prev), np.linalg.norm(p))
    got = kernels.param_change(p, prev)
    np.testing.assert_allclose(got, want, rtol=1e-13)
    np.testing.assert_array_equal(prev, p)
    assert kernels.param_change(p, prev) == (0.0, pytest.approx(want[1], rel=1e-13))
