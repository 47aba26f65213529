"""Scenarios: TOML files (the shipped ones in the package's ``scenarios/``), loaded and validated strictly.

Loading runs in two phases, both before anything is built or written:

1. :func:`load` parses the file, applies ``--set`` overrides to the raw tables, and validates
   every table against its schema (unknown keys, types, signs; the controller's own parameter
   model, found through the controller registry by ``controller.kind``).
2. :func:`resolve` compiles the model to learn n, broadcasts per-joint values to length n and
   checks everything that depends on the model (list lengths, the initial state inside the
   constraint box). The runner's build step then checks the controller's own conditions
   (initial errors inside the barriers).

Every error is a :class:`~blf_mujoco.errors.ScenarioError` naming the file and the dotted key.
Every key is documented in ``docs/scenarios.md``.

The package: :mod:`~blf_mujoco.scenario.config` (the schema), :mod:`~blf_mujoco.scenario.toml_io`
(reading, hardening, writing TOML), :mod:`~blf_mujoco.scenario.overrides` (``--set``),
:mod:`~blf_mujoco.scenario.load` (phase 1, the shipped scenarios) and
:mod:`~blf_mujoco.scenario.resolve` (phase 2). The names below are its public face.
"""

from blf_mujoco.scenario.config import (
    MAX_STEPS,
    ONE_HORIZON,
    SETTLE_FRACTION,
    ConstraintsCfg,
    FromModelCfg,
    InitialCfg,
    MetaCfg,
    MetricsCfg,
    ModelCfg,
    NominalCfg,
    OutputCfg,
    Scenario,
    ScenarioCfg,
    SimCfg,
    VideoCfg,
)
from blf_mujoco.scenario.load import SCENARIOS_DIR, from_dict, load, load_table, locate, shipped_scenarios
from blf_mujoco.scenario.overrides import _show, apply_overrides, parse_override
from blf_mujoco.scenario.resolve import Resolved, resolve
from blf_mujoco.scenario.toml_io import (
    MAX_FILE_BYTES,
    NEEDS,
    _toml_value,
    needs_line,
    parse_toml,
    read_needs,
    read_toml,
    to_toml,
)

__all__ = [
    "MAX_FILE_BYTES", "MAX_STEPS", "NEEDS", "needs_line", "read_needs", "ONE_HORIZON", "SETTLE_FRACTION",
    "SCENARIOS_DIR", "ConstraintsCfg", "FromModelCfg", "InitialCfg", "MetaCfg", "MetricsCfg", "ModelCfg",
    "NominalCfg", "OutputCfg", "Resolved", "Scenario", "ScenarioCfg", "SimCfg", "VideoCfg", "_show",
    "_toml_value", "apply_overrides", "from_dict", "load", "load_table", "locate", "parse_override",
    "parse_toml", "read_toml", "resolve", "shipped_scenarios", "to_toml",
]
