"""The MuJoCo plant wrapper and the controller's nominal model.

:class:`Plant` is the only place in the package that reads the simulated plant's MjData. It steps
the simulation and exposes the measurable state (q, q') and, separately, the ground truth used
for *scoring* only: M(q), the bias and passive forces, and from them the true

    f(q, q') = M(q)^-1 (qfrc_passive - qfrc_bias)        so that  q'' = f + M^-1 tau

(docs/errata.md#e2: the sign that makes (1) and (44) true).

:class:`NominalModel` is the controller's own model instance, compiled separately from the same
MJCF (possibly perturbed); it gives M(q), solves M(q) x = y, and gives G(q) and the bias and
passive forces for the control laws that use a model (PD with gravity compensation, computed torque).

Stepping uses MuJoCo's split step. After :meth:`Plant.reset` and after every :meth:`Plant.step`,
``mj_step1`` has run at the current state, so position- and velocity-dependent quantities
(M, its factorisation, qfrc_bias, qfrc_passive) are those of the state the controller is about to
act on; :meth:`Plant.step` writes ctrl and runs ``mj_step2`` (and plain ``mj_step`` for the
remaining physics substeps of one control period, ctrl held).
"""

from __future__ import annotations

import mujoco
import numpy as np

from blf_mujoco.arms import check_arm  # also routes MuJoCo's warnings to the "mujoco" logger

# Warnings that mean the simulation itself broke down (non-finite or exploding state).
_DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)


class Plant:
    """The simulated arm: n joints, n motors (gear 1), ids resolved once at construction."""

    def __init__(self, model: mujoco.MjModel):
        self.joint_names = check_arm(model)
        self.model = model
        self.data = mujoco.MjData(model)
        self.n = model.nu
        self.timestep = float(model.opt.timestep)  # s
        # Views into MjData (no copies): the measurable state.
        self.q = self.data.qpos  # rad
        self.qd = self.data.qvel  # rad/s
        self.ctrl = self.data.ctrl  # N m, after clamping to ctrlrange
        self.tau_lo = model.actuator_ctrlrange[:, 0].copy()
        self.tau_hi = model.actuator_ctrlrange[:, 1].copy()
        self._rhs = np.zeros((1, self.n))
        self._f = np.zeros((1, self.n))

    # ------------------------------------------------------------------ stepping
    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = qd0
        mujoco.mj_step1(self.model, self.data)

    def step(self, tau_cmd: np.ndarray, substeps: int = 1, disturbance: np.ndarray | None = None) -> None:
        """Apply ``tau_cmd`` (N m; clamped to ctrlrange as MuJoCo does) and a generalised
        ``disturbance`` force (N m, unclamped; held) for ``substeps`` physics steps."""
        np.clip(tau_cmd, self.tau_lo, self.tau_hi, out=self.ctrl)
        if disturbance is not None:
            self.data.qfrc_applied[:] = disturbance
        mujoco.mj_step2(self.model, self.data)
        for _ in range(substeps - 1):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    # ------------------------------------------------------------------ ground truth (scoring only)
    def true_f(self, out: np.ndarray) -> np.ndarray:
        """f = M^-1 (qfrc_passive - qfrc_bias) at the current state (rad/s^2), written into ``out``."""
        np.subtract(self.data.qfrc_passive, self.data.qfrc_bias, out=self._rhs[0])
        mujoco.mj_solveM(self.model, self.data, self._f, self._rhs)
        out[:] = self._f[0]
        return out

    def mass_matrix(self, out: np.ndarray | None = None) -> np.ndarray:
        """The plant's true M(q) (kg m^2) at the current state."""
        if out is None:
            out = np.zeros((self.n, self.n))
        mujoco.mj_fullM(self.model, self.data, out)
        return out

    def diverged(self) -> str | None:
        """Name of the first divergence warning MuJoCo raised, or None."""
        for w in _DIVERGENCE_WARNINGS:
            if self.data.warning[int(w)].number > 0:
                return w.name
        if not (np.isfinite(self.q).all() and np.isfinite(self.qd).all()):
            return "non-finite state"
        return None

    def warnings(self) -> dict[str, int]:
        """All MuJoCo warnings raised so far, by name, with their counts."""
        out = {}
        for name, w in mujoco.mjtWarning.__members__.items():
            if name == "mjNWARNING":
                continue
            k = self.data.warning[int(w)].number
            if k:
                out[name] = int(k)
        return out


class NominalModel:
    """A controller's model of the arm, from its own MjModel/MjData, never the plant's MjData.

    :meth:`update` runs only the position stages needed for the inertia matrix
    (kinematics, com positions, CRB, factorisation); velocities are not used.
    :meth:`gravity` gives G(q) and :meth:`dynamics` gives M(q) with the bias forces
    C(q, q') q' + G(q) and the passive forces (joint damping, springs) of this model, so that
    M q'' + bias - passive = tau. Usually compiled from the (possibly perturbed) nominal spec; the
    runner also compiles one from the plant's exact spec for controllers registered as oracles.
    """

    def __init__(self, model: mujoco.MjModel):
        check_arm(model)
        self.model = model
        self.data = mujoco.MjData(model)
        self.n = model.nv
        self.M = np.zeros((self.n, self.n))  # kg m^2, dense copy after update()
        self._x = np.zeros((1, self.n))
        self._y = np.zeros((1, self.n))
        self._rne = np.zeros(self.n)

    def update(self, q: np.ndarray) -> np.ndarray:
        """Compute and factorise M(q); returns the dense M (kg m^2), valid until the next update."""
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_crb(self.model, self.data)
        mujoco.mj_factorM(self.model, self.data)
        mujoco.mj_fullM(self.model, self.data, self.M)
        return self.M

    def gravity(self, q: np.ndarray, out: np.ndarray) -> np.ndarray:
        """G(q) (N m), the generalised gravity force at rest, written into ``out``.

        Leaves the factorisation of M untouched (it runs no CRB); the data's q' is set to 0.
        """
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_comVel(self.model, d)
        mujoco.mj_rne(self.model, d, 0, self._rne)
        out[:] = self._rne
        return out

    def dynamics(self, q: np.ndarray, qd: np.ndarray, bias: np.ndarray, passive: np.ndarray) -> np.ndarray:
        """M(q) (returned dense, factorised for :meth:`solve`), and into ``bias`` the Coriolis,
        centrifugal and gravity forces C(q, q') q' + G(q), into ``passive`` the passive forces
        (joint damping, springs; -F q' in eq. 1), all in N m: M q'' + bias - passive = tau."""
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_fwdPosition(self.model, d)
        mujoco.mj_fwdVelocity(self.model, d)
        mujoco.mj_fullM(self.model, d, self.M)
        bias[:] = d.qfrc_bias
        passive[:] = d.qfrc_passive
        return self.M

    def solve(self, y: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = M(q)^-1 y, with the factorisation from the last :meth:`update` or :meth:`dynamics`."""
        self._y[0] = y
        mujoco.mj_solveM(self.model, self.data, self._x, self._y)
        out[:] = self._x[0]
        return out
