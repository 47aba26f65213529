"""``blf-mujoco benchmark``: arms x conditions x controllers x seeds, compared like with like.

    blf-mujoco benchmark [SUITE] [--out DIR] [--docs PAGE.md] [--workers N] [--yes]
                         [--executor local|dask --address tcp://...]

A suite file (TOML; shipped ones in ``scenarios/benchmarks/``, found by name: ``default``,
``quick``) has one table, ``[benchmark]``, validated strictly (docs/benchmark.md documents every key):

    [benchmark]
    name = "quick"
    arms = ["paper_one_link", "two_link_sine"]     # shipped scenario names (or paths, relative to the suite)
    controllers = ["blf_lwnn", "pd", "ctc", "sat_pd"]  # presets, [benchmark.compare.<name>] tables or kinds
    seeds = 30                                     # per random condition; a deterministic one runs once
    reference = "blf_lwnn"                         # what the paired tests compare every controller with
    set = ["sim.t_end=2"]                          # overrides for every run
    [benchmark.arm_set]                            # overrides for one arm's runs
    paper_one_link = ["sim.t_end=3"]
    [benchmark.compare.sat_pd]                     # a controller table (as a scenario's [compare.<name>])
    kind = "sat_pd"
    kp = 50.0
    [benchmark.conditions.random_init]
    set = ['initial.random="around_reference"', "initial.spread_q=0.1"]
    [benchmark.ablation]                           # optional: these rows against the reference, on
    controllers = ["pd"]                           # violations, breakdowns, torque demand and tracking apart
    [benchmark.conditions.position]
    bind = "position"                              # the reference brought to level x b1 (binding.py)
    level = 0.97

The rules that make the comparison fair (docs/benchmark.md):

- **One horizon**: every run is scored from 0 to t_end (``sim.on_breakdown = "continue"``, put
  before the suite's overrides): a controller whose law breaks down goes on under its fallback,
  and its breakdown time is recorded.
- **Paired draws**: every random draw of a run (initial state, sensor noise, disturbances, plant
  perturbation) depends on (arm, condition, seed) alone: the scenario's seed and its streams, never
  the controller. A draw outside a controller's domain is ``outside_domain`` for it, never redrawn
  (``initial.random = "feasible"``, which redraws per controller, is refused).
- **Failure kinds apart**: failed = a violation of the realised state, a breakdown, a divergence or
  a rejection; saturation of the command is reported, not a failure.
- **Intervals and paired tests**: k/N with the Clopper-Pearson 95 % interval, the median rms e1
  with a bootstrap interval, CVaR 0.5 over seeds, and per controller against ``reference`` a
  Wilcoxon signed-rank test on rms e1 and an exact McNemar test on failures, Holm-adjusted within
  each arm and condition (:mod:`blf_mujoco.stats`). Raw rms is never pooled across arms.
- **Conditions that bind** (``bind``): the reference or the plant adjusted per arm so that the
  exact-model computed torque comes within ``level`` of one bound (:mod:`blf_mujoco.binding`); each
  condition's heading reports how close the reference and ``ctc_oracle`` come to each bound.

The runs go through :mod:`blf_mujoco.batch` (the folder, its lock, resume by fingerprint, local or
Dask executors). Outputs in DIR (default ``runs/benchmarks/<name>``): ``results.csv`` (one row per
run, with ``arm``, ``condition``, ``seed``, ``controller``), ``cells.csv`` (one row per condition,
arm and controller), ``ablation.csv`` (with ``[benchmark.ablation]``: one row per ablation condition, arm
and controller, :mod:`~blf_mujoco.benchmark.ablation`), ``summary.json``, ``benchmark.md`` and ``figures/``; ``--docs PAGE`` writes the
page there too (its figures beside it, in ``PAGE_figures/``).

The package: :mod:`~blf_mujoco.benchmark.suite` (the suite format and its validation),
:mod:`~blf_mujoco.benchmark.runs` (cells, pairing, running, the subcommand),
:mod:`~blf_mujoco.benchmark.tables` (tables and statistics), :mod:`~blf_mujoco.benchmark.ablation` (the
ablation table), :mod:`~blf_mujoco.benchmark.page`
(the Markdown page) and :mod:`~blf_mujoco.benchmark.plots` (figures).
"""

from blf_mujoco.benchmark.page import markdown, versions
from blf_mujoco.benchmark.runs import (
    Cell,
    add_parser,
    check_controllers,
    cmd_benchmark,
    count,
    is_random,
    iter_items,
    plan_cells,
    run_benchmark,
)
from blf_mujoco.benchmark.suite import (
    DEFAULT_LEVEL,
    SUITE_FORMAT,
    SUITES_DIR,
    BenchmarkCfg,
    BenchmarkFile,
    ConditionCfg,
    load,
    locate,
    shipped_suites,
)
from blf_mujoco.benchmark.tables import cell_table

__all__ = [
    "DEFAULT_LEVEL", "SUITES_DIR", "SUITE_FORMAT", "BenchmarkCfg", "BenchmarkFile", "Cell", "ConditionCfg",
    "add_parser", "cell_table", "check_controllers", "cmd_benchmark", "count", "is_random", "iter_items",
    "load", "locate", "markdown", "plan_cells", "run_benchmark", "shipped_suites", "versions",
]
