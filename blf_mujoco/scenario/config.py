"""The scenario schema: one strict pydantic model per TOML table (every key documented in
``docs/scenarios.md``), and :class:`Scenario`, a validated scenario (phase 1 of
:mod:`blf_mujoco.scenario`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from blf_mujoco.errors import ScenarioError
from blf_mujoco.injection import Disturbance, PlantCfg, SensorCfg
from blf_mujoco.schema import (
    AnySizeInt,
    NonNegativeFloat,
    NonNegPerJoint,
    OptPerJoint,
    OptPosPerJoint,
    PerJoint,
    PositiveFloat,
    SafeName,
    StrictModel,
)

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


#: A run no longer than ``metrics.settle_time`` (a short run) settles at this fraction of
#: ``sim.t_end`` instead: the "settled" metrics cover its second half (docs/scenarios.md#metrics).
SETTLE_FRACTION = 0.5


class LearningCfg(StrictModel):
    """``[metrics.learning]``: learning measured off the trajectory at the end of each reference
    period (blf_mujoco/learning.py; docs/outputs.md). Opt-in: absent, nothing is computed."""

    #: size of the held-out set over D: for n <= 2 joints a full grid of m per input, m the largest
    #: with m^(2n) <= points (at least 2); else this many scrambled Halton points
    points: int = Field(default=512, ge=16, le=65_536)
    #: the Halton set's own seed (n > 2), never the run's generator
    seed: int = Field(default=0, ge=0, le=2**63 - 1)


class MetricsCfg(StrictModel):
    #: s, start of the "settled" window of the metrics; at least sim.t_end: SETTLE_FRACTION x t_end
    settle_time: NonNegativeFloat = 2.0
    learning: LearningCfg | None = None  # [metrics.learning]: off unless given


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
    reference: dict[str, Any]  # validated by its kind's parameter model (blf_mujoco/references/)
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
        return scenario_tables(self)


def scenario_tables(scn) -> dict:
    """The tables of a scenario file for a :class:`Scenario` or a resolved one (anything with
    ``cfg``, ``controller``, ``model_params`` and ``reference``): what ``to_toml`` writes."""
    d = scn.cfg.model_dump(mode="python")
    d["controller"] = scn.controller.model_dump(mode="python")
    d["model"]["params"] = scn.model_params.model_dump(mode="python")
    d["reference"] = scn.reference.model_dump(mode="python")
    return d
