"""Reference trajectories y_d(t) with analytic first and second derivatives (Assumption 3), and
the registry of reference kinds (docs/scenarios.md, ``[reference]``).

- :mod:`~blf_mujoco.references.base`: :class:`RefSample`, the :class:`Reference` interface
  (evaluated in blocks), :class:`ReferenceContext` (what a builder is given: n, the control
  period, the scenario's initial q and model) and the registry :data:`REFERENCES`;
- :mod:`~blf_mujoco.references.checks`: the sampled check against the box, for kinds without a
  closed form;
- :mod:`~blf_mujoco.references.analytic`: ``sinusoid``, ``setpoint``, ``multisine``;
- :mod:`~blf_mujoco.references.waypoints`: ``waypoints`` (quintic, or ruckig timing);
- :mod:`~blf_mujoco.references.table`: ``table`` (a CSV/NPZ file and its C2 cubic spline);
- :mod:`~blf_mujoco.references.cartesian`: ``cartesian`` (an end-effector path IK'd on the
  scenario's model).

Importing the package registers every built-in kind.
"""

from blf_mujoco.references.analytic import Multisine, MultisineRefCfg, Setpoint, SetpointRefCfg, Sinusoid, SinusoidRefCfg
from blf_mujoco.references.base import (
    REFERENCES,
    Reference,
    ReferenceContext,
    ReferenceEntry,
    RefSample,
    block_times,
    build_reference,
    get_reference,
    reference_kinds,
    register_reference,
)
from blf_mujoco.references.cartesian import CartesianPath, CartesianRefCfg, circle_path, solve_path, waypoint_path
from blf_mujoco.references.checks import CHECK_DT
from blf_mujoco.references.table import (
    CSV_BYTES_PER_BYTE,
    Table,
    TableRefCfg,
    check_spline_bytes,
    cubic_range,
    cubic_spline,
    load_table,
    spline_bytes,
)
from blf_mujoco.references.waypoints import RUCKIG_SAMPLE_DT, LoopedTable, Waypoints, WaypointsRefCfg

__all__ = [
    "CHECK_DT", "CSV_BYTES_PER_BYTE", "REFERENCES", "RUCKIG_SAMPLE_DT",
    "CartesianPath", "CartesianRefCfg", "LoopedTable", "Multisine", "MultisineRefCfg", "RefSample",
    "Reference", "ReferenceContext", "ReferenceEntry", "Setpoint", "SetpointRefCfg", "Sinusoid",
    "SinusoidRefCfg", "Table", "TableRefCfg", "Waypoints", "WaypointsRefCfg",
    "block_times", "build_reference", "check_spline_bytes", "circle_path", "cubic_range", "cubic_spline",
    "get_reference", "load_table", "reference_kinds", "register_reference", "solve_path", "spline_bytes",
    "waypoint_path",
]
