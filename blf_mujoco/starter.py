"""``blf-mujoco init MODEL``: a commented starter scenario for an arm, gains scaled to the arm.

The hard part of using the BLF law on a new arm is its gains; this writes a scenario that runs:

- the constraint box from the model's limits (URDF <limit>, MJCF range / actuatorfrcrange) where
  it has them, else stated guesses;
- the home pose (the model's ``home`` keyframe, else the centre of the box), and a sinusoid that
  starts there at rest (docs/errata.md#o3) and stays well inside the box and under the velocity
  bound;
- BLF gains where the e2-e3 loop is stable at the control rate: k3 per joint in proportion to
  that joint's inertia, k2 M_ii(q0) x (omega dt target) / dt, so that omega dt = 0.05 per joint (the rule
  ``blf-mujoco check`` reports: docs/errata.md#o1), capped at a tenth of tau_d, then all scaled
  down if the coupled loop's omega dt (sqrt(lambda_max(K2^-1 M^-1 K3^2 M^-1 K2^-1)) dt) exceeds
  0.08;
- the locally weighted NN with fields allocated online.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import mujoco
import numpy as np

from blf_mujoco import arms
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.scenario.toml_io import _toml_value

OMEGA_DT_JOINT = 0.05  # target omega dt per joint (the diagonal estimate)
OMEGA_DT_MAX = 0.08  # the coupled loop's omega dt at most
TIMESTEP = 0.001  # s
OMEGA_REF = 1.0  # rad/s, the reference's frequency
#: The largest share of tau_d the reference may need with the model (the rest is the controller's).
TORQUE_SHARE = 0.7
#: Most joints of an arm init writes a starter for: the gains come from dense n x n inertia
#: matrices, their eigenvalues and 64 sampled poses (a chain of 100 hinges takes 1.3 s, of 400
#: 7.2 s, growing faster than n^2); the arms it is meant for have 1 to 7.
MAX_JOINTS = 100


def reference_torque(m, q0: np.ndarray, amp: np.ndarray, omega: float, points: int = 200) -> np.ndarray:
    """Per joint, max over one period of abs(tau) = abs(M(y_d) y_d'' + bias - passive) (N m) for
    the starter's reference y_d = q0 + amp + amp sin(omega t - pi/2), from the model ``m``
    (mj_inverse; the definition of ``blf-mujoco check``'s tau_ref)."""
    d = mujoco.MjData(m)
    n = q0.shape[0]
    need = np.zeros(n)
    for t in np.linspace(0.0, 2 * math.pi / omega, points, endpoint=False):
        ph = omega * t - math.pi / 2
        d.qpos[:n] = q0 + amp + amp * math.sin(ph)
        d.qvel[:n] = amp * omega * math.cos(ph)
        d.qacc[:n] = -amp * omega * omega * math.sin(ph)
        mujoco.mj_inverse(m, d)
        need = np.maximum(need, np.abs(d.qfrc_inverse[:n]))
    return need


def _fmt(x) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in x) + "]"


def relative_to(path: Path, folder: Path) -> str:
    """``path`` as the scenario file in ``folder`` names it: relative to that folder (so that the
    scenario and its arm move together; a scenario's files are read relative to its own folder),
    or absolute where no relative path exists (another drive)."""
    try:
        return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()
    except ValueError:
        return Path(path).resolve().as_posix()


def starter(model_name: str, joints: list[str] | None = None, folder: str | Path | None = None,
            gains: dict | None = None, tuned: str | None = None) -> str:
    """The TOML text of a starter scenario for a registered model (its default parameters), or for
    an arm file (MJCF ``.xml`` or URDF ``.urdf``: model ``file``, with ``joints`` the chain).

    ``folder``: where the scenario will be saved (default: the current directory, as for
    ``blf-mujoco init ARM.xml > my.toml``); the arm file is written relative to it. ``gains``:
    lambda1, lambda2, lambda3 and k3 found by :func:`tuned_starter` (``tuned``: how, a comment)."""
    from blf_mujoco import plugins

    file_params = None
    if model_name.lower().endswith((".xml", ".urdf")):
        path = Path(model_name)
        if not path.is_file():
            raise ConfigValueError("MODEL", f"no such file: {model_name}")
        file_params = {"file": str(path.resolve()), **({"joints": list(joints)} if joints else {})}
        shown = relative_to(path, Path(folder) if folder is not None else Path.cwd())
        model_name = "file"
    elif joints:
        raise ConfigValueError("--joints", "chooses the chain of an arm file (.xml or .urdf), not of a registered model")
    if joints and len(joints) > MAX_JOINTS:
        raise ConfigValueError("--joints", f"{len(joints)} joints: init writes starters for arms of at most {MAX_JOINTS}")
    plugins.ensure("models", model_name, "MODEL")
    if model_name not in arms.model_names():
        raise ConfigValueError("MODEL", f"unknown model {model_name!r}; known: {', '.join(arms.model_names())}")
    entry = arms.get_model(model_name)
    try:
        params = entry.params(**file_params) if file_params is not None else entry.params()
        entry.builder(params)
    except ValueError as exc:  # the importer's one line (an unknown joint, a floating base, NaN, ...)
        raise ConfigValueError("MODEL", getattr(exc, "message", str(exc)).strip().splitlines()[-1]) from None
    m = arms.compile_nominal(entry.builder(params))
    if m.nu > MAX_JOINTS:
        raise ConfigValueError("MODEL", f"the arm has {m.nu} joints: init writes starters for arms of at most "
                                        f"{MAX_JOINTS} (choose the chain with --joints)" if file_params else
                                        f"the model has {m.nu} joints: init writes starters for arms of at most {MAX_JOINTS}")
    try:
        joints = joints_chosen = arms.check_arm(m)
    except ValueError as exc:  # a registered model off the conventions (a NaN parameter, ...)
        raise ConfigValueError("MODEL", f"{model_name}: {exc}") from None
    n = len(joints)
    notes = []
    # A joint whose damping / inertia time constant is a few control periods makes f stiffer than
    # the loop can follow (docs/models.md: xArm7's URDF): add rotor inertia where the model can.
    d0 = mujoco.MjData(m)
    key0 = next((k for k in range(m.nkey) if m.key(k).name == "home"), None)
    if key0 is not None:
        d0.qpos[:] = m.key_qpos[key0][:n]
    mujoco.mj_forward(m, d0)
    M0 = np.zeros((n, n))
    mujoco.mj_fullM(m, d0, M0)
    lim0 = arms.model_limits(entry, params, m)
    v0 = np.asarray(lim0["velocity"], float)
    k2_est = np.where(np.isfinite(v0) & (v0 > 0), np.minimum(1.0, 0.5 * v0), 1.0)
    # (a) damping / inertia time constants of a few control periods; (b) links so light that the k3
    # the inertia allows (omega dt rule below) cannot carry their gravity torque, 1.5 x, until the NN
    # has learnt it: both call for rotor inertia (armature) that URDFs of geared motors omit.
    need_damping = m.dof_damping * 20 * TIMESTEP - np.diag(M0)
    need_gravity = 1.5 * np.abs(d0.qfrc_bias) * TIMESTEP / (OMEGA_DT_JOINT * k2_est) - np.diag(M0)
    need = float(max(np.max(need_damping), np.max(need_gravity), 0.0))
    armature = None
    if need > 0 and "armature" in type(params).model_fields:
        armature = float(f"{need * 1.2 + float(params.armature):.2g}")
        params = params.model_copy(update={"armature": armature})
        m = arms.compile_nominal(entry.builder(params))
        why = ("damping / inertia time constants below 20 control periods" if np.max(need_damping) >= np.max(need_gravity)
               else "links too light for the k3 that carries their gravity at this control rate")
        notes.append(f"{why}: [model.params] armature = {armature:g} kg m^2 added (rotor inertia the file omits)")
    lim = arms.model_limits(entry, params, m)
    lo, hi = np.asarray(lim["lower"], float), np.asarray(lim["upper"], float)
    vel, eff = np.asarray(lim["velocity"], float), np.asarray(lim["effort"], float)
    ranged = np.isfinite(hi - lo) & (hi - lo > 0)
    qc = np.where(ranged, 0.5 * (lo + hi), 0.0)
    b1 = np.where(ranged, 0.9 * 0.5 * (hi - lo), math.pi / 2)
    if not ranged.all():
        notes.append(f"no position range in the model for {[j for j, r in zip(joints, ranged) if not r]}: "
                     f"b1 = pi/2 about 0 is a guess")
    has_v = np.isfinite(vel) & (vel > 0)
    b2 = np.where(has_v, vel, 2.0)
    if not has_v.all():
        notes.append(f"no velocity limit in the model for {[j for j, h in zip(joints, has_v) if not h]}: "
                     f"b2 = 2 rad/s is a guess")
    d = mujoco.MjData(m)
    key = next((k for k in range(m.nkey) if m.key(k).name == "home"), None)
    q0 = np.array(m.key_qpos[key][:n]) if key is not None else qc.copy()
    q0 = np.clip(q0, qc - 0.7 * b1, qc + 0.7 * b1)  # inside the box, clear of its edges
    # The largest gravity torque over the box (sampled): a torque bound must carry it.
    gravity = np.zeros(n)
    for q in np.random.default_rng(0).uniform(qc - b1, qc + b1, size=(64, n)):
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        gravity = np.maximum(gravity, np.abs(d.qfrc_bias))
    has_e = np.isfinite(eff) & (eff > 0)
    tau_d = np.where(has_e, eff, np.maximum(3.0 * gravity, 1.0))
    if not has_e.all():
        notes.append(f"no effort limit in the model for {[j for j, h in zip(joints, has_e) if not h]}: "
                     f"tau_d = 3 x the largest gravity torque in the box (at least 1 N m) is a guess")
    # The reference: from q0 at rest, towards the box centre, inside 60 % of the box and 40 % of b2.
    room = 0.6 * b1 - np.abs(q0 - qc)
    amp = np.minimum.reduce([0.25 * b1, np.maximum(room, 0.0) / 2.0, 0.4 * b2 / OMEGA_REF, np.full(n, 0.5)])
    sign = np.where(q0 > qc, -1.0, 1.0)
    amp = sign * amp
    # The torque the reference needs with the model (M y_d'' + bias - passive): at most
    # TORQUE_SHARE of tau_d, else the amplitude shrinks (a heavier link cannot follow the lighter
    # one's reference under the same tau_d; check's hint names it).
    share = 0.0
    for _ in range(40):
        share = float(np.max(reference_torque(m, q0, amp, OMEGA_REF) / tau_d))
        if share <= TORQUE_SHARE:
            break
        amp = amp * 0.8
    if share > TORQUE_SHARE:
        raise ConfigValueError("MODEL", f"holding the home pose needs {share:.0%} of tau_d at some joint: no "
                                        f"reference init can write stays under {TORQUE_SHARE:.0%} of it")
    if not np.allclose(amp, sign * np.minimum.reduce([0.25 * b1, np.maximum(room, 0.0) / 2.0, 0.4 * b2 / OMEGA_REF,
                                                       np.full(n, 0.5)])):
        notes.append(f"the reference's amplitude is scaled down so that the torque it needs stays under "
                     f"{TORQUE_SHARE:.0%} of tau_d (now {share:.0%} at most)")
    offset = q0 + amp
    # Gains: the BLF barriers, and k3 from the per-joint inertia (omega ~ k3 / (k2 M_ii)).
    k1 = np.minimum(0.2, 0.3 * b1)
    k2 = np.minimum(1.0, 0.5 * b2)
    d.qpos[:] = q0  # M(q) at the home pose
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    M = np.zeros((n, n))
    mujoco.mj_fullM(m, d, M)
    k3 = np.minimum(OMEGA_DT_JOINT / TIMESTEP * k2 * np.diag(M), 0.1 * tau_d)
    k3 = np.maximum(k3, 1e-3)
    Minv = np.linalg.inv(M)
    A = ((1.0 / k2)[:, None] * Minv * (k3**2)[None, :]) @ Minv * (1.0 / k2)[None, :]
    omega_dt = float(np.sqrt(np.max(np.abs(np.linalg.eigvals(A))))) * TIMESTEP
    if omega_dt > OMEGA_DT_MAX:
        k3 = k3 * (OMEGA_DT_MAX / omega_dt)
        omega_dt = OMEGA_DT_MAX
    period = 2 * math.pi / OMEGA_REF
    lines = [
        (f"# Starter scenario for the arm in {shown}, written by" if file_params else
         f"# Starter scenario for the model {model_name!r} ({entry.description}), written by"),
        f"# `blf-mujoco init {shown if file_params else model_name}`. Every number below can be "
        "changed; `blf-mujoco check` says",
        "# whether the theorem's condition (35) holds and what omega dt the e2-e3 loop has.",
        "# Constraint box: " + ("the model's own limits (URDF <limit> / MJCF range), 0.9 x half of each "
                               "joint's range about its centre, the velocity and effort limits" if
                               not notes else "the model's limits where it has them; see the notes"),
        *[f"# NOTE: {x}" for x in notes],
        f"# Gains: k3 per joint from its inertia at home (omega dt {OMEGA_DT_JOINT} a joint, at most 0.1 x tau_d),",
        f"# coupled omega dt = {omega_dt:.3g} at {1 / TIMESTEP:g} Hz (docs/errata.md#o1).",
        "",
        "[scenario]",
        f'name = "{(Path(file_params["file"]).stem if file_params else model_name).replace(":", "_").replace(".", "_")}_starter"',
        f'description = "starter scenario for {Path(file_params["file"]).name if file_params else model_name}: '
        'a sinusoid from home at rest, the BLF law with an online LWNN"',
        "",
        "[model]",
        f'name = "{model_name}"',
        *([f"params = {{armature = {armature:g}}}   # kg m^2, see the note above"] if armature is not None
          and file_params is None else []),
        *(["", "[model.params]", f"file = {_toml_value(shown)}   # relative to this file's folder",
           f"joints = [{', '.join(repr(j).replace(chr(39), chr(34)) for j in joints_chosen)}]   # base to tip",
           *([f"armature = {armature:g}   # kg m^2, see the note above"] if armature is not None else [])]
          if file_params is not None else []),
        "",
        "[sim]",
        f"t_end = {3 * period:.8g}        # s, three periods of y_d",
        f"timestep = {TIMESTEP}",
        "",
        "[initial]",
        f"q = {_fmt(q0)}   # rad, the home pose",
        "qd = 0.0",
        "",
        "[constraints]",
        f"q_center = {_fmt(qc)}   # rad",
        f"b1 = {_fmt(b1)}   # rad, |q - q_center| <= b1",
        f"b2 = {_fmt(b2)}   # rad/s",
        f"tau_d = {_fmt(tau_d)}   # N m",
        "",
        "[reference]                # y_d = offset + A sin(t - pi/2): starts at q(0), at rest",
        'kind = "sinusoid"',
        f"amplitude = {_fmt(amp)}   # rad",
        f"omega = {OMEGA_REF}        # rad/s",
        "phase = -1.5707963267948966",
        f"offset = {_fmt(offset)}   # rad",
        "",
        "[controller]",
        *([f"# {line}" for line in tuned.splitlines()] if tuned else []),
        'kind = "blf"',
        *(_gain_lines(gains) if gains else ["lambda1 = 2.0", "lambda2 = 5.0", "lambda3 = 7.0"]),
        f"k1 = {_fmt(k1)}   # rad, barrier on e1",
        f"k2 = {_fmt(k2)}   # rad/s, barrier on e2",
        (f"k3 = {_fmt(np.broadcast_to(np.asarray(gains['k3'], float), (n,)))}   # N m, barrier on e3: tuned" if gains else
         f"k3 = {_fmt(k3)}   # N m, barrier on e3: from each joint's inertia (module docstring)"),
        "",
        "[controller.approximator]",
        'kind = "lwnn"',
        'layout = "online"          # fields allocated where the state goes',
        "mu = 0.4",
        "eta = 300.0               # learning rate (29): lower than panda_sine's 1000, which overshoots on some arms",
        "c_theta = 1000.0",
        "",
    ]
    return "\n".join(lines)


def _gain_lines(gains: dict) -> list[str]:
    def value(v):
        return _fmt(v) if isinstance(v, (list, tuple, np.ndarray)) else f"{float(v):.6g}"

    return [f"lambda1 = {value(gains['lambda1'])}   # tuned", f"lambda2 = {value(gains['lambda2'])}   # tuned",
            f"lambda3 = {value(gains['lambda3'])}   # tuned"]


def tuned_starter(model_name: str, joints: list[str] | None, folder: str | Path | None, trials: int, out: Path,
                  workers: int | None = None, progress: bool = False) -> tuple[str, dict]:
    """``init --tune N``: the starter, then its BLF gains (lambda1-3, k3) tuned by ``blf-mujoco tune``
    on the starter's own run (its arm, its reference, the model as the file gives it), ``trials``
    sets of gains and the starter's own; the tuning study in ``out``. Returns the starter with the
    tuned gains (the starter's own where none in range did better) and the tuning summary
    (``passed``: whether a run with them keeps every constraint and barrier)."""
    from blf_mujoco.scenario.load import _resolve_paths
    from blf_mujoco.scenario.toml_io import parse_toml
    from blf_mujoco.tuning import Tuner, one_line

    where = Path(folder) if folder is not None else Path.cwd()
    text = starter(model_name, joints, folder)
    source = str(where / "init-starter.toml")
    table = parse_toml(text, source)
    _resolve_paths(table, where.resolve())
    tuner = Tuner((table, source), "scenario", trials, seeds=1, name="init_tuned")
    s = tuner.run(out, workers, progress=progress)
    how = (f"gains tuned by `blf-mujoco init --tune {trials}`: {one_line(s)} (study: {out})")
    gains = {k: s["table"][k] for k in ("lambda1", "lambda2", "lambda3", "k3")}
    return starter(model_name, joints, folder, gains=gains, tuned=how), s
