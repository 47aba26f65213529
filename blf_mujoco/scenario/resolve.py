"""Phase 2: a validated scenario bound to its model: n from the compiled model, per-joint values
broadcast to length n, bounds from the model's limits, the initial state inside the box."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from blf_mujoco import arms, resources
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.scenario.config import SETTLE_FRACTION, ConstraintsCfg, Scenario, ScenarioCfg, scenario_tables
from blf_mujoco.schema import StrictModel, broadcast_per_joint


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
        return scenario_tables(self)  # the per-joint values broadcast to length n

    def build_spec(self):
        """A fresh MjSpec of this scenario's model (call once per compiled instance)."""
        return arms.get_model(self.cfg.model.name).builder(self.model_params)


def resolve(scn: Scenario) -> Resolved:
    """Bind the scenario to its model (phase 2): n, per-joint broadcasting, initial state in the box."""
    try:
        # compiled once per model and parameters (arms.nominal_model): the run's nominal model is a copy
        probe = arms.nominal_model(scn.cfg.model.name, scn.model_params)
        joint_names = arms.check_arm(probe)
        n = len(joint_names)
        cfg = broadcast_per_joint(scn.cfg, n, "")
        if cfg.metrics.settle_time >= cfg.sim.t_end:  # a short run: its second half is "settled"
            cfg = cfg.model_copy(update={"metrics": cfg.metrics.model_copy(
                update={"settle_time": SETTLE_FRACTION * cfg.sim.t_end})})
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

