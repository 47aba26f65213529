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
"""

from __future__ import annotations

import math
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from blf_mujoco import (
    cartesian,  # noqa: E402,F401  (registers the cartesian reference kind; mink is imported when used)
    arms,
    controllers,
    resources,
    shipped,
)
from blf_mujoco.errors import ConfigValueError, ScenarioError, printable
from blf_mujoco.injection import Disturbance, PlantCfg, SensorCfg
from blf_mujoco.reference import REFERENCES, get_reference, reference_kinds
from blf_mujoco.schema import (
    TOO_DEEP,
    AnySizeInt,
    NonNegativeFloat,
    NonNegPerJoint,
    OptPerJoint,
    OptPosPerJoint,
    PerJoint,
    PositiveFloat,
    SafeName,
    StrictModel,
    broadcast_per_joint,
    validate_table,
)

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


#: Most control periods one run may record (each is a row of every time-series column).
MAX_STEPS = 20_000_000


class MetaCfg(StrictModel):
    name: SafeName  # names the output folder runs/<name>: letters, digits, . _ -, at most 128
    description: str = ""
    #: seeds the run's numpy.random.Generator: any integer >= 0, beyond int64 too (as Gymnasium's
    #: reset(seed=...); docs/gymnasium.md#seeding)
    seed: AnySizeInt = Field(default=0, ge=0)


class ModelCfg(StrictModel):
    name: str  # a registered model (``blf-mujoco list`` lists them)
    params: dict[str, Any] = Field(default_factory=dict)  # the model's own parameters, if any


class SimCfg(StrictModel):
    t_end: PositiveFloat  # s
    timestep: PositiveFloat = 0.001  # s, physics step
    integrator: Literal["Euler", "implicit", "implicitfast"] = "Euler"
    control_decimation: int = Field(default=1, ge=1)  # physics steps per control period
    engine: Literal["auto", "python", "compiled"] = "auto"  # closed loop: see docs/scenarios.md
    #: where the controller's law becomes undefined (a barrier reached): "stop" the run there (the
    #: paper's reading, ``run``'s default), or "continue" under the controller's declared fallback so
    #: that every controller is scored to t_end (compare, sweep and benchmark set it; docs/outputs.md)
    on_breakdown: Literal["stop", "continue"] = "stop"


#: The override that compare, sweeps and benchmarks put before the user's: every controller is
#: scored from 0 to t_end (a breakdown goes on under the controller's fallback; docs/outputs.md).
ONE_HORIZON = 'sim.on_breakdown="continue"'


class InitialCfg(StrictModel):
    q: PerJoint = 0.0  # rad
    qd: PerJoint = 0.0  # rad/s
    #: "none": q, qd as given; "box": drawn uniformly in the constraint box D (scaled by
    #: random_fraction) from the run's generator; "around_reference": q drawn uniformly within
    #: spread_q of y_d(0) and q' within spread_qd of y_d'(0), inside D; "feasible": as "box", redrawn
    #: until the initial errors are inside this controller's barriers (so the draw depends on the
    #: controller: compare and benchmark refuse it). Only "feasible" ever redraws.
    random: Literal["none", "box", "around_reference", "feasible"] = "none"
    random_fraction: float = Field(default=1.0, gt=0, le=1)
    spread_q: NonNegPerJoint = 0.0  # rad, "around_reference"
    spread_qd: NonNegPerJoint = 0.0  # rad/s, "around_reference"


class FromModelCfg(StrictModel):
    """Bounds from the model's own limits (URDF <limit>, MJCF range / actuatorfrcrange), as fractions."""

    position: float = Field(default=0.9, gt=0, le=1)  # b1 = this x half the joint range, about its centre
    velocity: float = Field(default=1.0, gt=0, le=1)  # b2 = this x the velocity limit
    torque: float = Field(default=1.0, gt=0, le=1)  # tau_d = this x the effort limit


class ConstraintsCfg(StrictModel):
    b1: OptPosPerJoint = None  # rad, |q - q_center| <= b1
    b2: OptPosPerJoint = None  # rad/s, |q'| <= b2
    tau_d: OptPosPerJoint = None  # N m, |tau| <= tau_d; also the motors' ctrlrange
    q_center: OptPerJoint = None  # rad, centre of the position box (0, or the range's centre with from_model)
    #: fill the bounds not given from the model's limits (explicit numbers override)
    from_model: FromModelCfg | None = None
    #: false: a reference that leaves the box is run anyway (an infeasible reference: who keeps the
    #: box?); true (default): it is refused before the run, naming the reference key
    reference_inside: bool = True


class NominalCfg(StrictModel):
    mass_scale: PositiveFloat = 1.0  # the controller's model: every body's mass and inertia x this


class MetricsCfg(StrictModel):
    settle_time: NonNegativeFloat = 2.0  # s, start of the "settled" window of the metrics


class OutputCfg(StrictModel):
    plots: bool = True  # write the Fig. 1 panels
    #: control periods between recorded rows of the time series (1: every period). The metrics
    #: are accumulated over every period whatever this is; the breach or last row is always kept.
    record_every: int = Field(default=1, ge=1)


class VideoCfg(StrictModel):
    """An MP4 rendered offscreen while the run goes (``blf_mujoco.video``; docs/video.md)."""

    enabled: bool = False
    file: str = "video.mp4"  # relative to the run's output folder (or absolute); must end in .mp4
    fps: float = Field(default=30.0, gt=0, le=240)  # frames per simulated second (rounded to whole control periods)
    width: int = Field(default=960, ge=160, le=3840, multiple_of=2)  # px, whole frame (scene + panel)
    height: int = Field(default=540, ge=120, le=2160, multiple_of=2)  # px
    camera: str = "auto"  # "auto", "free" or a camera name of the model
    ghost: bool = True  # translucent arm at q = y_d(t)
    trail: NonNegativeFloat = 2.0  # s of end-effector trail (reference and actual); 0: none
    panel: bool = True  # side panel with t, |e1| against k1 and |tau| against tau_d


class ScenarioCfg(StrictModel):
    scenario: MetaCfg
    model: ModelCfg
    sim: SimCfg
    initial: InitialCfg = InitialCfg()
    constraints: ConstraintsCfg
    reference: dict[str, Any]  # validated by its kind's parameter model (blf_mujoco/reference.py)
    nominal: NominalCfg = NominalCfg()
    plant: PlantCfg = PlantCfg()  # model error on the plant side (blf_mujoco/injection.py)
    disturbances: list[Disturbance] = Field(default_factory=list)  # [[disturbances]]: torque disturbances
    sensor: SensorCfg = SensorCfg()  # measurement noise, quantisation, actuation delay
    controller: dict[str, Any]
    metrics: MetricsCfg = MetricsCfg()
    output: OutputCfg = OutputCfg()
    video: VideoCfg = VideoCfg()
    #: ``blf-mujoco compare``: per preset name, a controller table (overrides of a preset, or a new
    #: entry with its own ``kind``); validated when compare uses it (blf_mujoco/compare.py).
    compare: dict[str, dict[str, Any]] = Field(default_factory=dict)


@dataclass
class Scenario:
    """A validated scenario: ``cfg`` (schema-checked), ``controller`` (its kind's parameters)."""

    source: str  # file path (and overrides) for error messages
    cfg: ScenarioCfg
    controller: StrictModel
    model_params: StrictModel
    reference: StrictModel  # the [reference] table, validated by its kind's parameter model
    path: Path | None = None  # the file it was read from (None: a table, e.g. a dict or a compare entry)

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, key, message)

    def to_dict(self) -> dict:
        d = self.cfg.model_dump(mode="python")
        d["controller"] = self.controller.model_dump(mode="python")
        d["model"]["params"] = self.model_params.model_dump(mode="python")
        d["reference"] = self.reference.model_dump(mode="python")
        return d


# --------------------------------------------------------------------------------------- loading
#: Largest scenario or sweep file that is read (bytes); scenario files are a few kB.
MAX_FILE_BYTES = 4 * 2**20


def _int_too_long() -> str:
    return (f"integer too long (more than {sys.get_int_max_str_digits()} digits; integers must satisfy "
            f"abs(n) <= 2**63 - 1)")


def _is_int_limit(exc: ValueError) -> bool:
    """tomllib's int() hit the interpreter's limit on digits (sys.get_int_max_str_digits)."""
    return not isinstance(exc, tomllib.TOMLDecodeError) and "integer string conversion" in str(exc)


def _huge_int_key(text: str) -> str:
    """The dotted key of the first integer of ``text`` too long for ``int()``: each run of too many
    digits is replaced by a short out-of-range integer until the text parses, then
    the key holding that integer is named (the file is never converted whole). "" if not found."""
    limit = sys.get_int_max_str_digits()
    for _ in range(100):
        m = re.search(r"[0-9][0-9_]{%d,}" % limit, text)
        if m is None:
            return ""
        text = text[:m.start()] + "99999999999999999999" + text[m.end():]
        try:
            table = tomllib.loads(text)
        except (ValueError, RecursionError):
            continue
        stack: list[tuple[Any, str]] = [(table, "")]
        while stack:
            v, k = stack.pop()
            if isinstance(v, dict):
                stack.extend(reversed([(x, f"{k}.{n}" if k else n) for n, x in v.items()]))
            elif isinstance(v, list):
                stack.extend(reversed([(x, f"{k}[{i}]") for i, x in enumerate(v)]))
            elif isinstance(v, int) and v == 99999999999999999999:
                return k
        return ""
    return ""


def parse_toml(text: str, source: str) -> dict:
    """Parse TOML text; every failure is one :class:`ScenarioError` naming ``source`` (and the key of
    an integer too long to convert)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"invalid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses once per level of nested arrays and inline tables
        raise ScenarioError(source, "", TOO_DEEP) from None
    except ValueError as exc:
        if not _is_int_limit(exc):
            raise ScenarioError(source, "", f"invalid TOML: {exc}") from None
        key = _huge_int_key(text)
        raise ScenarioError(source, key, _int_too_long()) from None


def read_toml(path: str | Path, source: str) -> dict:
    """Read and parse a TOML file (a scenario or a sweep file) strictly: a file that cannot be read,
    is larger than :data:`MAX_FILE_BYTES`, is not UTF-8 (e.g. binary), is not TOML or nests too
    deeply is one :class:`ScenarioError` naming ``source``. A UTF-8 byte-order mark at the start is
    skipped (as Python's "utf-8-sig" does). The values are not checked here
    (:func:`blf_mujoco.schema.validate_table` does that, with the keys)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(source, "", f"larger than {MAX_FILE_BYTES // 2**20} MiB: not a scenario "
                                        f"or sweep file")
    data = data.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark (some editors write one), as "utf-8-sig"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(source, "", f"not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}): "
                                        f"a TOML file must be UTF-8; is it a binary file?") from None
    return parse_toml(text, source)


def parse_override(text: str) -> tuple[str, Any]:
    """``dotted.key=value`` -> (key, value); the value is read as TOML, else taken as a string.

    Raises ValueError for a malformed override, and :class:`ConfigValueError` (a ValueError) naming
    the key for a value that is TOML but cannot be used (an integer too long, too deep a nesting).
    """
    if "=" not in text:
        raise ValueError(f"--set '{_show(text)}': expected dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not p.strip() for p in key.split(".")):
        raise ValueError(f"--set '{_show(text)}': empty key")
    try:
        parsed = tomllib.loads(f"v = {raw}")
        value = parsed["v"] if len(parsed) == 1 else raw.strip()  # "1\nk = 2" is not one value
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    except RecursionError:
        raise ConfigValueError(key, TOO_DEEP) from None
    except ValueError as exc:
        if not _is_int_limit(exc):
            raise
        raise ConfigValueError(key, _int_too_long()) from None
    return key, value


def _show(override: str, limit: int = 100) -> str:
    """An override as shown in messages and in the ``source`` of a scenario: printable, one line,
    long values cut."""
    text = printable(override)
    return text if len(text) <= limit else f"{text[:limit - 30]}...({len(override)} characters)"


def apply_overrides(table: dict, overrides: list[tuple[str, Any]], source: str) -> None:
    for key, value in overrides:
        parts = key.split(".")
        node = table
        for i, p in enumerate(parts[:-1]):
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise ScenarioError(source, ".".join(parts[: i + 1]), "is a value, not a table: "
                                    f"cannot set {key}")
            node = child
        node[parts[-1]] = value


def load(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override and validate a scenario file, or a shipped scenario by name (phase 1)."""
    path = locate(path)
    source = printable(str(path))  # written into outputs (``# resolved from ...``): one clean line
    table = read_toml(path, source)
    _resolve_paths(table, Path(path).resolve().parent)
    scn = load_table(table, overrides, source)
    scn.path = Path(path)
    return scn


def _resolve_paths(table: dict, folder: Path) -> None:
    """Files a reference kind names (its ``path_fields``), given relative to the scenario file,
    become absolute (so a resolved copy of the scenario reruns from anywhere)."""
    model = table.get("model")
    if isinstance(model, dict) and isinstance(model.get("params"), dict):  # an arm from a file
        value = model["params"].get("file")
        if isinstance(value, str) and value and not Path(value).is_absolute() and (folder / value).exists():
            model["params"]["file"] = str((folder / value).resolve())
    ref = table.get("reference")
    if not isinstance(ref, dict) or ref.get("kind") not in reference_kinds():
        return
    for key in get_reference(ref["kind"]).path_fields:
        value = ref.get(key)
        if isinstance(value, str) and value and not Path(value).is_absolute() and (folder / value).exists():
            ref[key] = str((folder / value).resolve())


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
        if cfg.metrics.settle_time >= cfg.sim.t_end:
            raise ConfigValueError("metrics.settle_time", f"must be < sim.t_end = {cfg.sim.t_end}")
        if not cfg.video.file.lower().endswith(".mp4"):
            raise ConfigValueError("video.file", f"must end in .mp4 (H.264 in MP4), got {cfg.video.file!r}")
    except ConfigValueError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None
    return Scenario(source, cfg, ctrl, model_params, ref)


# ------------------------------------------------------------------------------------- resolving
@dataclass
class Resolved:
    """A scenario bound to its model: every per-joint value is a length-n array."""

    scenario: Scenario
    n: int
    joint_names: list[str]
    cfg: ScenarioCfg  # per-joint fields broadcast to lists of length n
    controller: StrictModel  # likewise
    model_params: StrictModel
    reference: StrictModel  # likewise
    q0: np.ndarray
    qd0: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    tau_d: np.ndarray
    q_center: np.ndarray

    @property
    def control_dt(self) -> float:
        return self.cfg.sim.timestep * self.cfg.sim.control_decimation

    @property
    def steps(self) -> int:
        return int(math.floor(self.cfg.sim.t_end / self.control_dt + 1e-9))

    def to_dict(self) -> dict:
        d = self.cfg.model_dump(mode="python")
        d["controller"] = self.controller.model_dump(mode="python")
        d["model"]["params"] = self.model_params.model_dump(mode="python")
        d["reference"] = self.reference.model_dump(mode="python")
        return d

    def build_spec(self):
        """A fresh MjSpec of this scenario's model (call once per compiled instance)."""
        return arms.get_model(self.cfg.model.name).builder(self.model_params)


def resolve(scn: Scenario) -> Resolved:
    """Bind the scenario to its model (phase 2): n, per-joint broadcasting, initial state in the box."""
    try:
        probe = arms.compile_nominal(arms.get_model(scn.cfg.model.name).builder(scn.model_params))
        joint_names = arms.check_arm(probe)
        n = len(joint_names)
        cfg = broadcast_per_joint(scn.cfg, n, "")
        ctrl = broadcast_per_joint(scn.controller, n, "controller")
        ref = broadcast_per_joint(scn.reference, n, "reference")
        delay = cfg.sensor.actuation_delay  # the loop's ring buffer of commands: delay + 1 rows of n
        resources.check_bytes("sensor.actuation_delay", resources.WORD * (delay + 1) * n,
                              f"a ring of {delay + 1} commands of {n} joints")
    except ConfigValueError as exc:
        raise scn.error(exc.key, exc.message) from None
    except ValueError as exc:
        raise scn.error("model.name", f"model does not follow the arm conventions: {exc}") from None
    arr = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    if cfg.constraints.from_model is not None:
        entry = arms.get_model(scn.cfg.model.name)
        try:
            limits = arms.model_limits(entry, scn.model_params, probe)
        except Exception as exc:  # noqa: BLE001 - a user's limits function: one line
            raise scn.error("constraints.from_model", f"the model's limits cannot be read: {exc}") from None
        cfg = cfg.model_copy(update={"constraints": _bounds_from_model(scn, cfg.constraints, limits, joint_names)})
    elif cfg.constraints.q_center is None:
        cfg = cfg.model_copy(update={"constraints": cfg.constraints.model_copy(update={"q_center": [0.0] * n})})
    c = cfg.constraints
    q0, qd0 = arr(cfg.initial.q), arr(cfg.initial.qd)
    b1, b2, qc = arr(c.b1), arr(c.b2), arr(c.q_center)
    for key, x, centre, bound, unit in (("initial.q", q0, qc, b1, "rad"),
                                        ("initial.qd", qd0, 0.0, b2, "rad/s")):
        bad = np.abs(x - centre) > bound
        if bad.any():
            i = int(np.argmax(bad))
            what = "constraints.b1" if key == "initial.q" else "constraints.b2"
            raise scn.error(key, f"joint {i}: {x[i]:.6g} {unit} is outside the constraint box "
                                 f"({what} = {bound[i]:.6g})")
    return Resolved(scn, n, joint_names, cfg, ctrl, scn.model_params, ref, q0, qd0, b1, b2, arr(c.tau_d), qc)


def _bounds_from_model(scn: Scenario, c: ConstraintsCfg, limits: dict, joints: list[str]) -> ConstraintsCfg:
    """b1, q_center, b2, tau_d from the model's limits where the scenario does not give them."""
    fm = c.from_model
    lo, hi = np.asarray(limits["lower"], float), np.asarray(limits["upper"], float)
    vel, eff = np.asarray(limits["velocity"], float), np.asarray(limits["effort"], float)

    def need(key: str, values: np.ndarray, what: str) -> None:
        bad = ~np.isfinite(values) | (values <= 0)
        if bad.any():
            j = joints[int(np.argmax(bad))]
            raise scn.error(f"constraints.{key}", f"the model gives no {what} for joint {j!r}: "
                                                  f"give constraints.{key}")

    update = {}
    ranged = np.isfinite(hi - lo) & (hi - lo > 0)
    if c.b1 is None:
        need("b1", hi - lo, "position range")
    if c.q_center is None:  # the range's centre; 0 where the model has no range (b1 given)
        update["q_center"] = [float(v) for v in np.where(ranged, 0.5 * (lo + hi), 0.0)]
    if c.b1 is None:
        update["b1"] = [float(v) for v in fm.position * 0.5 * (hi - lo)]
    if c.b2 is None:
        need("b2", vel, "velocity limit")
        update["b2"] = [float(v) for v in fm.velocity * vel]
    if c.tau_d is None:
        need("tau_d", eff, "effort (torque) limit")
        update["tau_d"] = [float(v) for v in fm.torque * eff]
    return c.model_copy(update=update)


# ------------------------------------------------------------------------------------ TOML output
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(table: dict) -> str:
    """Write nested dicts of scalars and lists as TOML (tables after plain keys, None dropped)."""
    lines: list[str] = []

    def emit(prefix: str, node: dict) -> None:
        plain = {k: v for k, v in node.items() if not isinstance(v, dict) and v is not None}
        subs = {k: v for k, v in node.items() if isinstance(v, dict)}
        if prefix and (plain or not subs):
            lines.append(f"[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{k} = {_toml_value(v)}")
        if prefix and plain:
            lines.append("")
        for k, v in subs.items():
            emit(f"{prefix}.{k}" if prefix else k, v)

    emit("", table)
    return "\n".join(lines).rstrip() + "\n"
