"""``blf-mujoco tune``: a controller's gains searched on a scenario's own runs (docs/tuning.md).

- :mod:`~blf_mujoco.tuning.space`: the gains a controller declares (``TUNABLE``) and ``--range``;
- :mod:`~blf_mujoco.tuning.study`: the objective, the optuna study (resumable), the tuned table.
"""

from blf_mujoco.tuning.space import Gain, apply, parse_range, space_for
from blf_mujoco.tuning.study import TUNING_SEED_BASE, Tuner, add_parser, cmd_tune, one_line, score

__all__ = ["TUNING_SEED_BASE", "Gain", "Tuner", "add_parser", "apply", "cmd_tune", "one_line", "parse_range",
           "score", "space_for"]
