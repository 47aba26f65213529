"""blf-mujoco: a MuJoCo testbed for constrained adaptive neural-network control of manipulators.

The controller is that of Wang, Sun, Pan & Yu, "Adaptive Neural Network Control for Constrained
Robot Manipulators" (ISNN 2017): backstepping with barrier Lyapunov functions on e1, e2, e3 and a
locally weighted NN that learns f(q, q') online. Equation numbers in docstrings are the paper's;
its errata are in docs/errata.md.

Scripting experiments::

    import blf_mujoco
    r = blf_mujoco.run("paper_one_link", overrides=["controller.c_theta=10.0"])
    r.status, r.metrics["rms_e1_settled"], r.series["e1"]

Layout (one module per concept, each layer importing only those below it): the map of the
modules and of one run's data flow is docs/architecture.md (tests/test_architecture.py keeps it
true). In short: ``scenario/`` loads and validates, ``build`` turns a resolved scenario into a
plant, a nominal model, a reference and a controller, ``phases``/``loop`` run the one control step,
``recording`` and ``metrics`` score it online, ``runner`` writes the run folder (``outputs``);
``arms/``, ``references/``, ``approximators/`` and ``controllers/`` hold the registered kinds.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

__version__ = "0.1.0"

from blf_mujoco import plugins as _plugins  # noqa: E402,F401  (Registry.lookup's resolver: plugins.ensure)

if TYPE_CHECKING:  # pragma: no cover
    from blf_mujoco.runner import RunResult


def run(scenario, overrides: list[str] | str | None = None, out: str | Path | None = None) -> RunResult:
    """Run one scenario and return its :class:`~blf_mujoco.runner.RunResult`: ``status``,
    ``stop_reason``, ``metrics`` (docs/outputs.md) and ``series`` (the time-series columns).

    ``scenario``: a path to a TOML file (str or os.PathLike), a shipped scenario's name
    (``"paper_one_link"``), a dict with the tables of a scenario file, or a loaded
    :class:`~blf_mujoco.scenario.Scenario`. ``overrides``: ``dotted.key=value`` strings, as
    ``blf-mujoco run --set`` (a list, or one string for one override: ``"sim.t_end=2.0"``; not for a
    loaded Scenario). ``out``: write the run folder there (a path; whole: staged and renamed into
    place), as ``blf-mujoco run --out``; None writes nothing.

    Invalid input, arguments of the wrong type included, raises
    :class:`blf_mujoco.errors.ScenarioError` (its message is the one line the CLI prints) before
    anything is run or written.
    """
    import os

    from blf_mujoco import runner
    from blf_mujoco import scenario as scenario_mod
    from blf_mujoco.errors import ScenarioError

    def refuse(key: str, expected: str, got) -> ScenarioError:
        return ScenarioError("blf_mujoco.run", key, f"expected {expected}, got {type(got).__name__}")

    if isinstance(overrides, str):
        overrides = [overrides]  # one override
    elif overrides is not None:
        if not isinstance(overrides, (list, tuple)):
            raise refuse("overrides", "a list of 'dotted.key=value' strings, one such string or None", overrides)
        for i, o in enumerate(overrides):
            if not isinstance(o, str):
                raise refuse(f"overrides[{i}]", "a 'dotted.key=value' string", o)
        overrides = list(overrides)
    if out is not None and (not isinstance(out, (str, os.PathLike)) or isinstance(os.fspath(out), bytes)):
        raise refuse("out", "a path (str or os.PathLike) or None", out)
    if out is not None and os.fspath(out) == "":
        raise ScenarioError("blf_mujoco.run", "out", "is empty: give a path, or None to write nothing")
    if isinstance(scenario, dict):
        scn = scenario_mod.load_table(scenario, overrides, "<dict>")
    elif isinstance(scenario, scenario_mod.Scenario):
        if overrides:
            raise ScenarioError(scenario.source, "overrides", "apply to a path, a name or a dict, not to a loaded Scenario")
        scn = scenario
    elif isinstance(scenario, (str, os.PathLike)) and not isinstance(os.fspath(scenario), bytes):
        scn = scenario_mod.load(scenario, overrides)
    else:
        raise refuse("scenario", "a path, a shipped scenario's name, a dict of tables or a Scenario", scenario)
    return runner.run_scenario(scn, Path(out) if out is not None else None)[1]
