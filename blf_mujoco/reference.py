"""Moved: the reference kinds are the package :mod:`blf_mujoco.references`.

Only :class:`RefSample` is left here, for the two imports in blf_mujoco/loop.py that another line
of work edits at the same time; once loop.py imports ``blf_mujoco.references``, delete this file.
"""

from blf_mujoco.references.base import RefSample

__all__ = ["RefSample"]
