"""MuJoCo's warnings (a bad XML value, a diverging state, ...) routed to the ``mujoco`` logger.

The logger has no handler of its own: a library prints nothing. ``blf-mujoco`` shows them on stderr
unless ``--quiet``; a run counts them in metrics["mujoco_warnings"] either way (MjData.warning).
MuJoCo's default handler would print them and append them to MUJOCO_LOG.TXT in the current folder.
The handler is installed when this module is imported, before any model of the package is compiled.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

import mujoco

MUJOCO_LOGGER = logging.getLogger("mujoco")
MUJOCO_LOGGER.addHandler(logging.NullHandler())
_captures: list[list[str]] = []


def log_mujoco_warning(message: str) -> None:
    MUJOCO_LOGGER.warning(message.strip())


def _mujoco_warning(message: str) -> None:
    if _captures:
        _captures[-1].append(message.strip())
    else:
        log_mujoco_warning(message)


@contextlib.contextmanager
def mujoco_warnings_captured() -> Iterator[list[str]]:
    """Within the block, MuJoCo's warnings are collected in the list it gives, not logged (whatever
    handler was installed since, e.g. dm_control's, is put back after it)."""
    box: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_mujoco_warning)
    _captures.append(box)
    try:
        yield box
    finally:
        _captures.remove(box)
        mujoco.set_mju_user_warning(previous)


mujoco.set_mju_user_warning(_mujoco_warning)  # before any model of the package is compiled
