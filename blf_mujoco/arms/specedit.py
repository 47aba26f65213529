"""Edits of an arm's spec that the importer (:mod:`blf_mujoco.arms.importer`) makes against the
reference model compiled from the unmodified file: unreadable meshes dropped, a removed joint's body
placed at its lock value, inertias written as explicit inertials."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from blf_mujoco.arms.urdf import READABLE_MESHES
from blf_mujoco.arms.urdf import err as _err

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)


def drop_unreadable_meshes(spec: mujoco.MjSpec, path: Path, report: list[str]) -> None:
    base = Path(spec.modelfiledir) if spec.modelfiledir else path.parent
    meshdir = Path(spec.meshdir) if spec.meshdir else Path()
    if not meshdir.is_absolute():
        meshdir = base / meshdir
    drop = []
    for mesh in spec.meshes:
        if not mesh.file:
            continue
        full = Path(mesh.file) if Path(mesh.file).is_absolute() else meshdir / mesh.file
        if full.suffix.lower() not in READABLE_MESHES:
            drop.append(mesh)
        elif not full.is_file():
            raise _err(path, f"mesh '{mesh.name or mesh.file}' ({mesh.file}): file not found in {meshdir}")
    if not drop:
        return
    names = {m.name for m in drop}
    geoms = [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in names]
    for g in geoms:
        spec.delete(g)
    for m in drop:
        spec.delete(m)
    report.append(f"dropped {len(drop)} mesh(es) MuJoCo cannot read "
                  f"({', '.join(sorted({Path(m.file).suffix for m in drop}))}) and their {len(geoms)} geom(s)")


def chain_ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    while body > 0:
        out.append(body)
        body = int(model.body_parentid[body])
    return out


def _quat_mul(a, b) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def lock_body(spec_body, model: mujoco.MjModel, j: int, value: float) -> None:
    """Place the joint's body at joint value ``value`` (the joint is deleted afterwards)."""
    b = int(model.jnt_bodyid[j])
    P = model.body_pos[b].copy()
    Q = model.body_quat[b].copy()
    delta = value - float(model.qpos0[model.jnt_qposadr[j]])
    axis = model.jnt_axis[j].copy()
    if model.jnt_type[j] == _HINGE:
        c = model.jnt_pos[j].copy()
        Rd = np.zeros(4)
        mujoco.mju_axisAngle2Quat(Rd, axis, delta)
        rc = np.zeros(3)
        mujoco.mju_rotVecQuat(rc, c, Rd)
        shift = np.zeros(3)
        mujoco.mju_rotVecQuat(shift, c - rc, Q)
        P = P + shift
        Q = _quat_mul(Q, Rd)
    else:
        shift = np.zeros(3)
        mujoco.mju_rotVecQuat(shift, axis * delta, Q)
        P = P + shift
    spec_body.pos = P
    spec_body.quat = Q
    spec_body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT


def by_id(elements, count: int, path: Path, kind: str) -> list:
    """Spec elements ordered by their id in the last compiled model."""
    out = [None] * count
    for el in elements:
        if 0 <= el.id < count:
            out[el.id] = el
    if any(el is None for el in out):
        raise _err(path, f"cannot match the spec's {kind} elements to the compiled model")
    return out


def explicit_inertias(spec: mujoco.MjSpec, model: mujoco.MjModel, path: Path) -> int:
    """Write the compiled mass and inertia of every body whose inertia MuJoCo derives from its geoms
    into the spec as an explicit inertial, so that :func:`blf_mujoco.arms.compile.scale_masses`
    scales all of them; a body whose inertial the file states keeps it as stated (a URDF's full
    inertia matrix included). Returns how many were derived from geoms."""
    from_geoms = spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    bodies = by_id(spec.bodies, model.nbody, path, "body")
    derived = 0
    for b in range(1, model.nbody):
        body = bodies[b]
        if model.body_mass[b] <= 0 or (body.explicitinertial and not from_geoms):
            continue
        derived += 1
        body.mass = float(model.body_mass[b])
        body.ipos = model.body_ipos[b].copy()
        body.iquat = model.body_iquat[b].copy()
        body.ialt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        body.inertia = model.body_inertia[b].copy()
        body.fullinertia = [np.nan] * 6
        body.explicitinertial = True
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    return derived
