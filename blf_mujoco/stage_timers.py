"""MuJoCo's stage timers (``MjData.timer``), paused while the closed loop runs.

The ``mujoco`` Python bindings install a clock callback in MuJoCo's global ``mjcb_time`` when they
are imported (``mujoco.get_mjcb_time()`` still answers None), so that ``MjData.timer`` adds up each
stage's time. MuJoCo then calls it at the start and the end of every timed stage: 28 to 32 times
per ``mj_step`` of the shipped arms, 2 more per step of the closed loop (the nominal model's
factorisation), ``python bench/stage_clock.py``. On this project's machine that is 0.8 us of a
compiled-loop ``mj_step`` on one link (1.98 against 1.16 us) and 0.85 us on Panda (3.88 against
3.03), ``python bench/closed_loop.py`` (docs/speed.md).

No number of a run depends on the timers, and nothing in blf-mujoco reads ``MjData.timer``, so
:class:`blf_mujoco.loop.Loop` pauses them while it steps (:func:`paused`): the callback is set to
NULL and whatever was installed before (the bindings' clock, or a user's own) is put back after,
also when the loop raises. The pause is counted, so loops that run at once (nested, or in threads)
put the callback back only when the last one ends. While a loop runs, ``MjData.timer`` of every
model in the process stays as it was.
"""

from __future__ import annotations

import ctypes
import threading
from contextlib import contextmanager

from blf_mujoco.kernels import libmujoco_path

__all__ = ["paused", "installed"]

_lock = threading.Lock()
_depth = 0
_saved: int | None = None


def _slot() -> ctypes.c_void_p | None:
    """MuJoCo's ``mjcb_time`` (a C function pointer, in the library the bindings loaded), or None
    where the library does not export it."""
    try:
        return ctypes.c_void_p.in_dll(ctypes.CDLL(libmujoco_path()), "mjcb_time")
    except (OSError, ValueError, AttributeError):
        return None


_SLOT = _slot()


def installed() -> bool:
    """Whether a clock callback is installed now (MuJoCo then times its stages)."""
    return _SLOT is not None and bool(_SLOT.value)


@contextmanager
def paused():
    """MuJoCo's stage timers off inside the block, the previous callback back after it."""
    global _depth, _saved
    if _SLOT is None:
        yield
        return
    with _lock:
        if _depth == 0:
            _saved = _SLOT.value
            _SLOT.value = None
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _SLOT.value = _saved
                _saved = None
