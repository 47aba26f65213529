"""Phase 1: a scenario file (or a shipped one by name) read, overridden and validated against the
schema and the kind's own parameter models (controller, model, reference, approximator)."""

from __future__ import annotations

import math
from pathlib import Path

from blf_mujoco import arms, controllers, shipped
from blf_mujoco.errors import ConfigValueError, ScenarioError, printable
from blf_mujoco.references import REFERENCES, get_reference, reference_kinds
from blf_mujoco.scenario.config import MAX_STEPS, Scenario, ScenarioCfg
from blf_mujoco.scenario.overrides import _show, apply_overrides, parse_override
from blf_mujoco.scenario.toml_io import read_needs, read_toml
from blf_mujoco.schema import validate_table

#: The shipped scenarios (package data): ``blf-mujoco run NAME`` finds ``NAME.toml`` here.
SCENARIOS_DIR = shipped.SCENARIOS_DIR


def shipped_scenarios() -> list[str]:
    """Names of the shipped scenarios (``sweeps/NAME`` for the shipped sweep files)."""
    names = [p.stem for p in SCENARIOS_DIR.glob("*.toml")]
    names += [f"sweeps/{p.stem}" for p in SCENARIOS_DIR.glob("sweeps/*.toml")]
    return sorted(names)


def locate(name_or_path: str | Path) -> Path:
    """A scenario argument as a file: an existing path as given, else a shipped scenario by name
    (``paper_one_link`` or ``paper_one_link.toml``). A missing one is returned unchanged, so that
    reading it reports the path the user gave."""
    path = Path(name_or_path)
    if path.exists():
        return path
    text = str(name_or_path)
    bare = text.removeprefix("sweeps/")
    if bare and "/" not in bare and "\\" not in bare and bare not in (".", ".."):
        shipped = SCENARIOS_DIR / (text if text.endswith(".toml") else f"{text}.toml")
        if shipped.is_file():
            return shipped
    return path


def load(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override and validate a scenario file, or a shipped scenario by name (phase 1)."""
    path = locate(path)
    source = printable(str(path))  # written into outputs (``# resolved from ...``): one clean line
    table = read_toml(path, source)
    _resolve_paths(table, Path(path).resolve().parent)  # relative to the scenario file
    try:
        scn = load_table(table, overrides, source)
    except ScenarioError as exc:
        needs = read_needs(path)  # a resolved scenario that was run with plugins: say which
        if needs and exc.key.split(".")[0] in ("controller", "model", "reference") and "unknown" in exc.message:
            raise ScenarioError(exc.source, exc.key, f"{exc.message} (this scenario was written by a run "
                                                     f"with plugins: give {needs})") from None
        raise
    scn.path = Path(path)
    return scn


def _resolve_paths(table: dict, folder: Path, shipped: bool = False) -> None:
    """Files a scenario names (``model.params.file``, a reference kind's ``path_fields``) given as
    relative paths become absolute where the file exists relative to ``folder`` (a reference's file:
    else to the shipped scenarios folder if ``shipped``, as its reader looks), so that a resolved
    copy of the scenario (``scenario.toml`` of a run) reruns from anywhere. A file found in neither
    is left as given (its reader then names the key)."""

    def absolute(node: dict, key: str, folders: list[Path]) -> None:
        value = node.get(key)
        if not isinstance(value, str) or not value or Path(value).expanduser().is_absolute():
            return
        for folder in folders:
            if (folder / value).exists():
                node[key] = str((folder / value).resolve())
                return

    model = table.get("model")
    if isinstance(model, dict) and isinstance(model.get("params"), dict):  # an arm from a file
        absolute(model["params"], "file", [folder])
    ref = table.get("reference")
    if not isinstance(ref, dict) or ref.get("kind") not in reference_kinds():
        return
    for key in get_reference(ref["kind"]).path_fields:
        absolute(ref, key, [folder, SCENARIOS_DIR] if shipped else [folder])


def load_table(table: dict, overrides: list[str] | None, source: str) -> Scenario:
    """Apply ``--set`` style overrides to a scenario's tables (a copy) and validate them; ``source``
    names them in errors (a file path, or e.g. ``<dict>``)."""
    import copy

    table = copy.deepcopy(table)
    parsed = []
    with_set = f"{source} (with --set {' '.join(_show(o) for o in overrides)})" if overrides else source
    for o in overrides or []:
        try:
            parsed.append(parse_override(o))
        except ConfigValueError as exc:
            raise ScenarioError(with_set, exc.key, exc.message) from None
        except ValueError as exc:
            raise ScenarioError(source, "", str(exc)) from None
    apply_overrides(table, parsed, with_set)
    # A path set on the command line, or not found beside the scenario file, is relative to the
    # current directory (a table file: else to the shipped scenarios folder, as its reader looks):
    # written absolute, the resolved scenario reruns from anywhere.
    _resolve_paths(table, Path.cwd(), shipped=True)
    return from_dict(table, with_set)


def from_dict(table: dict, source: str) -> Scenario:
    try:
        cfg = validate_table(ScenarioCfg, table, "")
        if cfg.constraints.from_model is None:
            for key in ("b1", "b2", "tau_d"):
                if getattr(cfg.constraints, key) is None:
                    raise ConfigValueError(f"constraints.{key}", "missing required key (or give "
                                           "constraints.from_model to take it from the model's limits)")
        # Each kind's table is validated here, once, by its registry (a "module:factory" kind or an
        # installed package's entry point is made known first: blf_mujoco.plugins.ensure).
        _, ctrl = controllers.CONTROLLERS.validate(cfg.controller, "controller")
        model_params = arms.MODELS.lookup(cfg.model.name, "model.name").params
        model_params = validate_table(model_params, cfg.model.params, "model.params")
        _, ref = REFERENCES.validate(cfg.reference, "reference")
        approx = getattr(ctrl, "approximator", None)
        if isinstance(approx, dict):  # a nested registry table: validated now, and built from that
            from blf_mujoco.approximators import APPROXIMATORS

            ctrl = ctrl.model_copy(update={"approximator": APPROXIMATORS.validate(approx, "controller.approximator")[1]})
        steps = cfg.sim.t_end / (cfg.sim.timestep * cfg.sim.control_decimation)
        if steps < 1:
            raise ConfigValueError("sim.t_end", "shorter than one control period")
        if steps > MAX_STEPS * cfg.output.record_every:
            raise ConfigValueError("sim.timestep", f"sim.t_end / (timestep x control_decimation) = "
                                   f"{steps:.3g} control periods, recorded every {cfg.output.record_every}: "
                                   f"at most {MAX_STEPS:.0e} rows are recorded (raise output.record_every, "
                                   f"shorten the run or use a longer step)")
        if cfg.sensor.actuation_delay > min(steps, MAX_STEPS):  # its ring buffer has delay + 1 rows
            raise ConfigValueError("sensor.actuation_delay", f"{cfg.sensor.actuation_delay} control periods: "
                                   f"longer than the run ({math.floor(steps)} periods)")
        if not cfg.video.file.lower().endswith(".mp4"):
            raise ConfigValueError("video.file", f"must end in .mp4 (H.264 in MP4), got {cfg.video.file!r}")
    except ConfigValueError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None
    return Scenario(source, cfg, ctrl, model_params, ref)

