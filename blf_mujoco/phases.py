"""The control step, written once: the phases of one control period, compiled, that every driver
runs (through :func:`run`; the driver is :class:`blf_mujoco.loop.Loop`).

Per control period k (t = k dt), in this order, in :func:`run`:

1. **observe**: y_d, y_d', y_d'' from the reference block; the measured state
   q_m = Q(q + n_q), q'_m = Q(q' + n_qd) (noise and quantisation, ``[sensor]``).
2. **control**: the controller writes tau_cmd from (t, q_m, q'_m, y_d...). It is either a compiled
   law (the BLF law of eqs. 6-19 with f_hat = 0 or the locally weighted NN, inside :func:`run`)
   or a call back into Python (any other controller, the dm_control / Gymnasium agent's action),
   through a C function pointer (numba first-class function; about 0.5 us a call). A non-zero
   code from it ends the run at this step (a barrier reached: the law is undefined; the row holds
   the state with NaN torque, since none was applied).
3. **actuate**: the actuation delay (``sensor.actuation_delay`` periods) gives tau_applied, which
   is clamped to ctrlrange into MuJoCo's ctrl.
4. **score**: the true state and the ground truth f = M^-1 (qfrc_passive - qfrc_bias) of the plant
   at this state, and, where a metric needs it (``PlantView.score_qdd``: f_u of a controller with
   f_hat and minv_tau), q'' = f + M^-1 tau_a without the disturbance (tau_a: tau_applied clamped
   to ctrlrange), and M^-1 e3 with the true M (``PlantView.e3_row``: the ``minv_e3_true`` column of
   a controller with e3, minv_e3 and f_hat); scoring only: never seen by a controller.
5. **step**: the disturbance force into qfrc_applied, ``mj_step2``, ``control_decimation - 1``
   plain steps, ``mj_step1`` at the new state. What MuJoCo actually applied (``actuator_force``)
   is the ``tau`` column.
6. **record**: row k of the block buffer (every signal, every step; the recorder thins and
   streams it, :mod:`blf_mujoco.recording`).
7. **check**: the control was *rejected* if MuJoCo discarded it (``mjWARN_BADCTRL``: it zeroes
   every ctrl when one is NaN or beyond 1e10); the run *diverged* if qpos, q' or q'' is bad by
   MuJoCo's own rule (NaN or beyond 1e10, ``mju_isBad``). Both end the run after this row (which
   holds the torque MuJoCo applied: 0 for a rejected control); the first bad state is never
   recorded.

"Engines" differ only in how phase 2 is called: ``compiled`` runs the BLF kernels inside
:func:`run`, ``python`` calls the controller object back (:class:`Callback`). The Python
:class:`~blf_mujoco.controllers.blf.BLFController` calls the very kernels the compiled phase calls,
so the two give bit-identical series (tests/test_engines.py proves it); every other phase is the
same code for every engine, the runner and the environments alike.

The records read here (:mod:`blf_mujoco.views`) are unpacked by field name once per call of
:func:`run`, not per step.
"""

from __future__ import annotations

import ctypes
import math

import numba.experimental.function_type  # noqa: F401  (first-class functions: the Python callback)
import numpy as np
from numba import njit, types

from blf_mujoco import kernels
from blf_mujoco.views import DIST as _DIST
from blf_mujoco.views import MINV_E3_TRUE as _MINV_E3_TRUE
from blf_mujoco.views import QD as _QD
from blf_mujoco.views import QDD as _QDD
from blf_mujoco.views import QDM as _QDM
from blf_mujoco.views import QM as _QM
from blf_mujoco.views import TAU as _TAU
from blf_mujoco.views import TAU_APPLIED as _TAU_APPLIED
from blf_mujoco.views import TAU_CMD as _TAU_CMD
from blf_mujoco.views import YD as _YD
from blf_mujoco.views import YD_DDOT as _YD_DDOT
from blf_mujoco.views import YD_DOT as _YD_DOT
from blf_mujoco.views import F as _F
from blf_mujoco.views import Q as _Q

#: Codes returned by :func:`run` (besides 0, and a controller's own positive codes).
DIVERGED = -1
REJECTED = -2
#: The Python control phase raised: a controller's failure in compute ends the run (status
#: "error", :attr:`blf_mujoco.loop.PythonControl.failure`); KeyboardInterrupt, or an agent's phase
#: raising, is re-raised by the driver (the phase's ``error``).
CALLBACK_ERROR = -3
BREAKDOWN = -4  # from the callback: the law was undefined at this step and its fallback acted (the run goes on)

#: The NN's evaluate and update are timed (the monotonic clock, about 25 ns a read) on every
#: NN_TIMED_EVERY-th step it runs, and its time is the sampled mean times its steps
#: (``nn_ns`` = [sampled ns, sampled steps, NN steps]; :attr:`blf_mujoco.loop.Loop.nn_time_s`).
NN_TIMED_EVERY = 16

_MAXVAL = 1e10  # mjMAXVAL: MuJoCo's bound on qpos, qvel, qacc and ctrl (mju_isBad)


# ----------------------------------------------------------------------------- the Python callback
_CALLBACK_SIG = types.int64(types.int64)
_CFUNC = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_int64)


class Callback(types.WrapperAddressProtocol):
    """A Python function ``fn(k) -> code`` that the compiled loop calls as its control phase.

    ``fn`` must not raise (a C caller cannot take an exception): wrap it so that it returns
    :data:`CALLBACK_ERROR` and keeps the exception (see :class:`PythonControl`): as ``error``
    for the driver to re-raise, or as the phase's ``failure`` that ends the run."""

    def __init__(self, fn):
        self._cfunc = _CFUNC(fn)  # held: the pointer is valid while this object lives
        self._address = ctypes.cast(self._cfunc, ctypes.c_void_p).value

    def __wrapper_address__(self) -> int:
        return self._address

    def signature(self):
        return _CALLBACK_SIG


NOT_CALLED = Callback(lambda k: CALLBACK_ERROR)  # the compiled law's placeholder


# ----------------------------------------------------------------------------- the phases
@njit(cache=True)
def observe(r, I, L, qpos, qvel):
    """Phase 1: the reference of block row r, and the measured state."""
    _observe(r, I.yd, I.yd_dot, I.yd_ddot, I.noise_q, I.noise_qd, I.quant_q, I.quant_qd, L, qpos, qvel)


@njit(cache=True, inline="always")
def _observe(r, yd, yd_dot, yd_ddot, noise_q, noise_qd, quant_q, quant_qd, L, qpos, qvel):
    """:func:`observe` on the block's arrays, read by element (no row views: each view of an
    array costs a reference count, an atomic update, in every step); the measurement is
    :func:`blf_mujoco.kernels.measure`'s arithmetic."""
    for i in range(qpos.shape[0]):
        L[_YD, i] = yd[r, i]
        L[_YD_DOT, i] = yd_dot[r, i]
        L[_YD_DDOT, i] = yd_ddot[r, i]
        x = qpos[i] + noise_q[r, i]
        if quant_q[i] > 0.0:
            x = quant_q[i] * np.round(x / quant_q[i])
        L[_QM, i] = x
        v = qvel[i] + noise_qd[r, i]
        if quant_qd[i] > 0.0:
            v = quant_qd[i] * np.round(v / quant_qd[i])
        L[_QDM, i] = v


@njit(cache=True, inline="always")
def _record(r, t, buf, L, C, counts):
    """Phase 6: row r of the record block = [t, L (row-major), C (row-major), n_active, n_fields]."""
    buf[r, 0] = t
    j = 1
    for a in range(L.shape[0]):
        for i in range(L.shape[1]):
            buf[r, j] = L[a, i]
            j += 1
    for a in range(C.shape[0]):
        for i in range(C.shape[1]):
            buf[r, j] = C[a, i]
            j += 1
    buf[r, j] = counts[0]
    buf[r, j + 1] = counts[1]


@njit(cache=True, inline="always")
def _bad(x):
    for i in range(x.shape[0]):
        if not abs(x[i]) <= _MAXVAL:  # also NaN
            return True
    return False


@njit(cache=True)
def run(k0, k1, b0, dt, P, I, L, C, buf, counts, mode, law, nom, nn, callback, clock, nn_ns, bd):
    """Control periods k0 .. k1 - 1 (all inside the input/record block that starts at step b0).

    ``mode`` 1: the compiled BLF law (``law``, ``nom``, ``nn``); 0: ``callback(k)`` (which has
    written tau_cmd, the controller's signals C and the counters). Returns (steps done, code):
    code 0 ok, > 0 the controller stopped (its code), DIVERGED, REJECTED or CALLBACK_ERROR.

    A breakdown (the law undefined at a step) stops the run with the controller's code, or, when
    the law has a fallback to go on with (``law.hold`` > 0, or the callback's BREAKDOWN), is counted
    in ``bd`` = [first step (-1: none), steps in breakdown, first code, its error's value] and the
    run goes on.

    The named tuples are unpacked by field name once, here, not per step (a field read from a
    tuple argument in every step costs about 1 us on a 7-DOF arm).
    """
    # Borrowed (kernels.borrowed): no reference counting on the arrays below, the caller holds them.
    P, I, L, C, buf, counts, law, nom, nn, clock, nn_ns, bd = kernels.borrowed(
        (P, I, L, C, buf, counts, law, nom, nn, clock, nn_ns, bd))
    qpos, qvel, qacc, ctrl, applied_force = P.qpos, P.qvel, P.qacc, P.ctrl, P.actuator_force
    pm, pd, passive, bias, rhs, sol, lo, hi = P.m, P.d, P.qfrc_passive, P.qfrc_bias, P.rhs, P.sol, P.lo, P.hi
    substeps, rhs1 = P.substeps, P.rhs[0]
    qfrc_applied, score_qdd, e3_row = P.qfrc_applied, P.score_qdd, P.e3_row
    dist, ring = I.dist, I.ring
    yd_b, yd_dot_b, yd_ddot_b, noise_q, noise_qd, quant_q, quant_qd = (I.yd, I.yd_dot, I.yd_ddot, I.noise_q,
                                                                      I.noise_qd, I.quant_q, I.quant_qd)
    qm, qdm, tau, tau_applied, tau_mj, f = L[_QM], L[_QDM], L[_TAU_CMD], L[_TAU_APPLIED], L[_TAU], L[_F]
    qdd, minv_e3_true = L[_QDD], L[_MINV_E3_TRUE]
    yd, yd_dot, yd_ddot = L[_YD], L[_YD_DOT], L[_YD_DDOT]
    # The BLF law (controllers/blf.py; eqs. 6-19) and its NN (approximators/lwnn.py; eqs. 21-30).
    lambda1, k1_, k2_, k3_, lambda2 = law.lambda1, law.k1, law.k2, law.k3, law.lambda2
    decay, k3dt, e3_state = law.decay, law.k3dt, law.e3_state
    e1, alpha1, e2, alpha1_dot, xi, s, X = law.e1, law.alpha1, law.e2, law.alpha1_dot, law.xi, law.s, law.X
    v, tau_r, e3, minv_e3, u, f_hat = law.v, law.tau_r, law.e3, law.minv_e3, law.u, law.f_hat
    minv_tau, tau_c, rhs3, sol3 = law.minv_tau, law.tau_c, law.rhs3, law.sol3
    tau_d, anti_windup, xi_update, hold = law.tau_d, law.anti_windup, law.xi_update, law.hold
    quad = law.quadratic
    quad3 = quad[2]
    nm, nd, nqpos, nM = nom.m, nom.d, nom.qpos, nom.M
    nn_on, nf = nn.kind == 1, nn.nf
    n_offset, n_scale, n_centers, n_mu2, n_theta = nn.offset, nn.scale, nn.centers, nn.mu2, nn.theta
    n_mu2_new, n_allocate, n_w_gen, n_xn, n_active = nn.mu2_new, nn.allocate, nn.w_gen, nn.xn, nn.active
    n_wbar, n_phi, n_dt_eta, n_c_theta = nn.wbar, nn.phi, nn.dt_eta, nn.c_theta
    n_leak_kind, n_dt_eta_sigma = nn.leak_kind, nn.dt_eta_sigma
    cv = nn.composite
    comp_on, psi_f, last, live, cstate = cv.on, cv.psi_f, cv.last, cv.live, cv.state
    qd_prev, a_f, b_f, eps = cv.qd_prev, cv.a_f, cv.b_f, cv.eps
    c_alpha, c_inv_dt, c_dt_gain, c_horizon = cv.alpha, cv.inv_dt, cv.dt_gain, cv.horizon
    n = qpos.shape[0]
    for k in range(k0, k1):
        t = k * dt
        r = k - b0
        # 1. observe
        _observe(r, yd_b, yd_dot_b, yd_ddot_b, noise_q, noise_qd, quant_q, quant_qd, L, qpos, qvel)
        # 2. control
        if mode == 1:  # the compiled BLF law: the kernels BLFController calls, in its order
            code = kernels.blf_errors(qm, qdm, yd, yd_dot, yd_ddot, lambda1, k1_, k2_, hold, quad, e1, alpha1, e2,
                                      alpha1_dot, xi, s, X)
            if code != 0 and hold > 0.0:  # a breakdown step under the held-barrier fallback: go on
                if bd[0] < 0:
                    bd[0] = k
                    bd[2] = code
                    bd[3] = e1[code - 1] if code <= n else e2[code - 1 - n]
                bd[1] += 1
                code = 0
            if code != 0:  # as BLFController._errors: no value of another instant in the breach row
                for i in range(n):
                    f_hat[i] = math.nan
                    tau_r[i] = math.nan
                    e3[i] = math.nan
                    minv_e3[i] = math.nan
                    minv_tau[i] = math.nan
                counts[0] = 0
            else:
                na = 0
                timed = nn_on and nn_ns[2] % NN_TIMED_EVERY == 0  # the NN's time, sampled
                t0 = kernels.monotonic_ns(clock) if timed else 0
                if nn_on:
                    na = kernels.lwnn_evaluate(X, n_offset, n_scale, n_centers, n_mu2, n_theta, nf, n_mu2_new,
                                               n_allocate, n_w_gen, n_xn, n_active, n_wbar, n_phi, f_hat)
                t1 = kernels.monotonic_ns(clock) if timed else 0
                kernels.blf_torque(nm, nd, nqpos, nM, qm, e2, s, f_hat, lambda2, v, tau_r, e3_state, e3, tau,
                                   xi, minv_e3, u, k3_, decay, k3dt, quad3, tau_d, tau_c, minv_tau, rhs3, sol3)
                t2 = kernels.monotonic_ns(clock) if timed else 0
                if nn_on:
                    kernels.anti_windup(xi, tau, tau_d, anti_windup, xi_update)
                    if n_leak_kind != 0:  # sigma- or e-modification, as the LWNN's update
                        kernels.lwnn_leak(n_theta, nf, xi_update, n_leak_kind, n_dt_eta_sigma)
                    if comp_on:  # composite adaptation, as BLFController.compute and the LWNN's update
                        kernels.lwnn_update_composite(n_theta, n_active, na, n_wbar, n_phi, xi_update,
                                                      n_dt_eta, n_c_theta, psi_f, last, live, cstate, qdm,
                                                      qd_prev, a_f, minv_tau, b_f, eps, c_alpha, c_inv_dt,
                                                      c_dt_gain, c_horizon)
                    else:
                        kernels.lwnn_update(n_theta, n_active, na, n_wbar, n_phi, xi_update, n_dt_eta, n_c_theta)
                    if timed:
                        nn_ns[0] += t1 - t0 + kernels.monotonic_ns(clock) - t2
                        nn_ns[1] += 1
                    nn_ns[2] += 1
                counts[0] = na
            counts[1] = nf[0] if nn_on else 0
        else:
            code = callback(k)
            if code == CALLBACK_ERROR:
                return k, code
            if code == BREAKDOWN:  # the controller's fallback acted: counted, and the run goes on
                if bd[0] < 0:
                    bd[0] = k
                bd[1] += 1
                code = 0
        # 4. score (the true state and f at this state), and the disturbance of this period
        for i in range(n):
            L[_Q, i] = qpos[i]
            L[_QD, i] = qvel[i]
            L[_DIST, i] = dist[r, i]
        if code != 0:  # the controller stopped: no torque was applied at this step
            for i in range(n):
                tau[i] = math.nan
                tau_applied[i] = math.nan
                tau_mj[i] = math.nan
                qdd[i] = math.nan
                minv_e3_true[i] = math.nan  # as minv_e3: no e3 acted at this step
            kernels.plant_true_f(pm, pd, passive, bias, rhs1, f)
            _record(r, t, buf, L, C, counts)
            return k + 1, code
        # 3. actuate
        kernels.delay(ring, k, tau, tau_applied)
        if score_qdd:  # q'' only where a recorded column scores it (metrics.needs_qdd)
            kernels.plant_f_accel(pm, pd, passive, bias, tau_applied, lo, hi, rhs, sol, f, qdd)
        else:
            kernels.plant_true_f(pm, pd, passive, bias, rhs1, f)
        if e3_row >= 0:  # M^-1 e3 with the true M, where a metric scores it (metrics.needs_minv_e3_true)
            kernels.plant_solve_row(pm, pd, C, e3_row, rhs1, minv_e3_true)
        # 5. step
        kernels.plant_step(pm, pd, ctrl, tau_applied, lo, hi, substeps, qfrc_applied, dist, r)
        rejected = False
        for i in range(n):
            tau_mj[i] = applied_force[i]
            # MuJoCo discards every control when one is NaN or beyond 1e10 (mjWARN_BADCTRL): the
            # motors (gear 1, gain 1) then apply 0 where the clamped command was not 0.
            if applied_force[i] == 0.0 and not (ctrl[i] == 0.0):
                rejected = True
        # 6. record
        _record(r, t, buf, L, C, counts)
        # 7. check
        if rejected:
            return k + 1, REJECTED
        if _bad(qpos) or _bad(qvel) or _bad(qacc):
            return k + 1, DIVERGED
    return k1, 0
