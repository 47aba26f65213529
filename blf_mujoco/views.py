"""What the compiled loop takes: its signal table and the named records that cross into compiled
code (the plant, the input block, and a compiled control law: the BLF law, its nominal model and
its NN).

A controller with a compiled form builds these records from its own arrays (shared, not copied):
:meth:`blf_mujoco.controllers.blf.BLFController.compiled_form` the :class:`BLFLaw` and
:class:`NominalView`, an approximator's ``compiled_view`` the :class:`NNView`
(:mod:`blf_mujoco.approximators.lwnn`, :mod:`blf_mujoco.approximators.zero`). The loop
(:mod:`blf_mujoco.loop`, :mod:`blf_mujoco.phases`) reads them by field name. This module imports
neither the loop nor a controller: both sides depend on it, it depends on neither.

Every record is a named tuple built by keyword: a missing, unknown or misspelt field is an error
when it is built.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Rows of the loop's signal table (each a length-n array), in this order; recorded columns.
LOOP_SIGNALS = ("q", "qd", "yd", "yd_dot", "yd_ddot", "tau_cmd", "f", "q_meas", "qd_meas",
                "tau_applied", "tau", "disturbance", "qdd", "minv_e3_true")
(Q, QD, YD, YD_DOT, YD_DDOT, TAU_CMD, F, QM, QDM, TAU_APPLIED, TAU, DIST,
 QDD, MINV_E3_TRUE) = range(len(LOOP_SIGNALS))


def signal_table(n: int) -> np.ndarray:
    """The loop's signal table: one row per :data:`LOOP_SIGNALS` entry, n columns."""
    return np.zeros((len(LOOP_SIGNALS), n))


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (``a`` itself stays writable: the compiled loop writes it)."""
    v = a.view()
    v.flags.writeable = False
    return v


class PlantView(NamedTuple):
    """The simulated plant: addresses of its MjModel/MjData and views into MjData."""

    m: int  # MjModel address
    d: int  # MjData address
    qpos: np.ndarray  # rad
    qvel: np.ndarray  # rad/s
    qacc: np.ndarray  # rad/s^2
    ctrl: np.ndarray  # N m, the clamped command written to MuJoCo
    actuator_force: np.ndarray  # N m, what MuJoCo applied
    qfrc_bias: np.ndarray  # N m
    qfrc_passive: np.ndarray  # N m
    qfrc_applied: np.ndarray  # N m, the disturbance
    lo: np.ndarray  # N m, ctrlrange
    hi: np.ndarray  # N m
    rhs: np.ndarray  # (2, n) N m, scratch: the right-hand sides of f and q''
    sol: np.ndarray  # (2, n) rad/s^2, scratch: their solutions
    substeps: int  # physics steps per control period
    score_qdd: bool  # compute q'' (the ``qdd`` column): only where it is recorded (metrics.needs_qdd)
    #: the row of the controller's signals that holds e3 (N m), whose M^-1 e3 with the plant's true M
    #: is the ``minv_e3_true`` column (rad/s^2; scoring only); -1: not scored (metrics.needs_minv_e3_true)
    e3_row: int


class Inputs(NamedTuple):
    """One block of what the loop reads per step (row i: step block start + i), and the
    per-run injection state."""

    yd: np.ndarray  # (B, n) rad
    yd_dot: np.ndarray  # (B, n) rad/s
    yd_ddot: np.ndarray  # (B, n) rad/s^2
    dist: np.ndarray  # (B, n) N m
    noise_q: np.ndarray  # (B, n) rad
    noise_qd: np.ndarray  # (B, n) rad/s
    quant_q: np.ndarray  # (n,) rad, 0: none
    quant_qd: np.ndarray  # (n,) rad/s
    ring: np.ndarray  # (delay + 1, n) N m, the actuation delay line


class NominalView(NamedTuple):
    """The controller's nominal model (never the plant's)."""

    m: int
    d: int
    qpos: np.ndarray
    M: np.ndarray  # (n, n) kg m^2


class BLFLaw(NamedTuple):
    """Gains, states and signals of the BLF law (controllers/blf.py; eqs. 6-19)."""

    lambda1: np.ndarray  # 1/s
    k1: np.ndarray  # rad
    k2: np.ndarray  # rad/s
    k3: np.ndarray  # N m
    lambda2: float  # 1/s
    decay: float  # exp(-lambda3 dt)
    k3dt: np.ndarray  # k3 dt
    e1: np.ndarray
    alpha1: np.ndarray
    e2: np.ndarray
    alpha1_dot: np.ndarray
    xi: np.ndarray
    s: np.ndarray
    X: np.ndarray  # (2n,) NN input
    v: np.ndarray
    tau_r: np.ndarray
    e3_state: np.ndarray
    e3: np.ndarray
    minv_e3: np.ndarray
    u: np.ndarray
    f_hat: np.ndarray
    tau_d: np.ndarray  # N m, the motors' bound (anti-windup)
    anti_windup: bool  # no NN update on the joints whose command is beyond tau_d
    xi_update: np.ndarray  # the learning signal the update gets (xi, masked by anti-windup)
    minv_tau: np.ndarray  # rad/s^2, M_n^-1 tau_a: the nominal model's input acceleration
    tau_c: np.ndarray  # N m, scratch: tau_a = the command clipped to +-tau_d
    rhs3: np.ndarray  # (3, n) scratch: e3, xi, tau_a, solved at once (kernels.blf_torque)
    sol3: np.ndarray  # (3, n) scratch: their solutions
    hold: float  # 0: a barrier reached stops the run; in (0, 1): the fallback's held fraction (kernels.blf_errors)
    quadratic: np.ndarray  # (3,) bool: the layers e1, e2, e3 with the quadratic V_i instead of the log barrier


class CompositeView(NamedTuple):
    """Slotine-Li composite adaptation of the LWNN (approximators/composite.py, (C1)-(C4)); ``on`` False: off."""

    on: bool
    psi_f: np.ndarray  # (capacity, 2n + 1) filtered regressors
    last: np.ndarray  # (capacity,) int64
    live: np.ndarray  # (capacity,) int64
    state: np.ndarray  # (2,) int64: periods seen, live fields
    qd_prev: np.ndarray
    a_f: np.ndarray
    b_f: np.ndarray
    eps: np.ndarray
    alpha: float
    inv_dt: float
    dt_gain: float
    horizon: int


def composite_view(pf, n: int, psi_f: np.ndarray, last: np.ndarray, live: np.ndarray) -> CompositeView:
    """The CompositeView of a :class:`~blf_mujoco.approximators.composite.PredictionFilter` (arrays
    shared), or the typed placeholder of composite adaptation off (``pf`` None)."""
    if pf is None:
        z = np.zeros(n)
        return CompositeView(on=False, psi_f=psi_f, last=last, live=live, state=np.zeros(2, dtype=np.int64),
                             qd_prev=z, a_f=z, b_f=z, eps=z, alpha=0.0, inv_dt=0.0, dt_gain=0.0,
                             horizon=0)
    return CompositeView(on=True, psi_f=psi_f, last=last, live=live, state=pf.state, qd_prev=pf.qd_prev,
                         a_f=pf.a_f, b_f=pf.b_f, eps=pf.eps, alpha=pf.alpha,
                         inv_dt=pf.inv_dt, dt_gain=pf.dt_gain, horizon=pf.horizon)


class NNView(NamedTuple):
    """The locally weighted NN (approximators/lwnn.py; eqs. 21-30); ``kind`` 0: f_hat = 0."""

    kind: int
    composite: CompositeView
    offset: np.ndarray
    scale: np.ndarray
    centers: np.ndarray
    mu2: np.ndarray
    theta: np.ndarray
    nf: np.ndarray
    mu2_new: float
    allocate: bool
    w_gen: float
    xn: np.ndarray
    active: np.ndarray
    wbar: np.ndarray
    phi: np.ndarray
    dt_eta: float
    c_theta: float
    leak_kind: int  # leakage of the update (approximators/leakage.py): 0 none, 1 sigma-, 2 e-modification
    dt_eta_sigma: float  # dt eta sigma of (L1)-(L2)


def no_nn(n: int) -> NNView:
    """The NNView of f_hat = 0 (typed placeholders, so that one compiled loop serves both)."""
    d = 2 * n
    off = composite_view(None, n, np.zeros((1, d + 1)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    return NNView(kind=0, composite=off, offset=np.zeros(d), scale=np.ones(d), centers=np.zeros((1, d)), mu2=np.ones(1),
                  theta=np.zeros((1, d + 1, n)), nf=np.zeros(1, dtype=np.int64), mu2_new=1.0,
                  allocate=False, w_gen=0.0, xn=np.zeros(d), active=np.zeros(1, dtype=np.int64),
                  wbar=np.zeros(1), phi=np.zeros((1, d + 1)), dt_eta=0.0, c_theta=1.0, leak_kind=0,
                  dt_eta_sigma=0.0)


def placeholder_law() -> tuple[BLFLaw, NominalView, NNView]:
    """Typed placeholders of the compiled law, for a control phase that calls back into Python."""
    z = np.zeros(1)
    law = BLFLaw(lambda1=z, k1=z, k2=z, k3=z, lambda2=0.0, decay=0.0, k3dt=z, e1=z, alpha1=z, e2=z,
                 alpha1_dot=z, xi=z, s=z, X=np.zeros(2), v=z, tau_r=z, e3_state=z, e3=z, minv_e3=z, u=z,
                 f_hat=z, tau_d=z, anti_windup=False, xi_update=np.zeros(1), minv_tau=z, tau_c=z,
                 rhs3=np.zeros((3, 1)), sol3=np.zeros((3, 1)), hold=0.0, quadratic=np.zeros(3, dtype=np.bool_))
    return law, NominalView(m=0, d=0, qpos=z, M=np.zeros((1, 1))), no_nn(1)


PLACEHOLDER = placeholder_law()
