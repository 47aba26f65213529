"""The compiled closed loop: the BLF controller with f_hat = 0 or the locally weighted NN, a
sinusoidal (or constant) reference, the plant and the recorder, in one numba function.

It calls exactly the kernels of :mod:`blf_mujoco.kernels` that the Python objects call, in the same
order as :func:`blf_mujoco.runner.simulate`'s Python loop, and writes into the same recorder
buffers, so the two engines give the same time series (a test checks it). What it saves is the
Python interpreter between the kernels: on a 7-DOF arm the Python loop spends most of its time
there (``bench/closed_loop.py`` measures both).

The runner runs it in chunks, returning to Python for progress and observers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from blf_mujoco import kernels
from blf_mujoco.approximators.lwnn import LocallyWeightedNN
from blf_mujoco.approximators.zero import Zero
from blf_mujoco.controllers.blf import BLFController

#: Names of the recorded signals the compiled loop writes, in the order of its ``rec`` tuple.
REC_NAMES = ("q", "qd", "yd", "yd_dot", "yd_ddot", "tau_cmd", "f", "e1", "e2", "e3", "alpha1", "xi",
             "tau_r", "f_hat", "minv_e3", "q_meas", "qd_meas", "tau_applied")


def eligible(setup) -> str | None:
    """None if the compiled loop can run this setup, else the reason it cannot."""
    c = setup.controller
    if not isinstance(c, BLFController):
        return f"controller {type(c).__name__} has no compiled form (only blf)"
    if not isinstance(c.approximator, (LocallyWeightedNN, Zero)):
        return f"approximator {type(c.approximator).__name__} has no compiled form (only none, lwnn)"
    if setup.reference.sinusoid_params() is None:
        return f"reference {type(setup.reference).__name__} has no compiled form"
    return None


@njit(cache=True)
def _row(k, t, rec, q, qd, yd, yd_dot, yd_ddot, tau, f, e1, e2, e3, alpha1, xi, tau_r, f_hat, minv_e3,
         qm, qdm, tau_applied, n_active, na, n_fields, nf):
    (r_t, r_q, r_qd, r_yd, r_ydd, r_yddd, r_tau, r_f, r_e1, r_e2, r_e3, r_a1, r_xi, r_taur, r_fh,
     r_me3, r_qm, r_qdm, r_tap) = rec
    r_t[k] = t
    for i in range(q.shape[0]):
        r_qm[k, i] = qm[i]
        r_qdm[k, i] = qdm[i]
        r_tap[k, i] = tau_applied[i]
        r_q[k, i] = q[i]
        r_qd[k, i] = qd[i]
        r_yd[k, i] = yd[i]
        r_ydd[k, i] = yd_dot[i]
        r_yddd[k, i] = yd_ddot[i]
        r_tau[k, i] = tau[i]
        r_f[k, i] = f[i]
        r_e1[k, i] = e1[i]
        r_e2[k, i] = e2[i]
        r_e3[k, i] = e3[i]
        r_a1[k, i] = alpha1[i]
        r_xi[k, i] = xi[i]
        r_taur[k, i] = tau_r[i]
        r_fh[k, i] = f_hat[i]
        r_me3[k, i] = minv_e3[i]
    n_active[k] = na
    n_fields[k] = nf


@njit(cache=True)
def closed_loop(k0, k1, dt, substeps, plant, sensor, nominal, ref, blf, nn, rec, counts, timing):
    """Control periods k0 .. k1-1. Returns (rows done, code): code 0 ok, > 0 a barrier code of
    :func:`kernels.blf_errors` (the breach row recorded with NaN torque), -1 non-finite state."""
    pm, pd, qpos, qvel, ctrl, qfrc_bias, qfrc_passive, lo, hi, rhs, f, qfrc_applied, dist = plant
    noise_q, noise_qd, quant_q, quant_qd, qm, qdm, ring, tau_applied = sensor
    nm, nd, nqpos, M = nominal
    amp, omega, phase, offset, yd, yd_dot, yd_ddot = ref
    (lambda1, k1_, k2_, k3_, lambda2, decay, k3dt, e1, alpha1, e2, alpha1_dot, xi, s, X, v, tau_r,
     e3_state, e3, tau, minv_e3, u, f_hat) = blf
    (kind, x_off, x_scale, centers, mu2, theta, nf, mu2_new, allocate, w_gen, xn, active, wbar, phi,
     dt_eta, c_theta) = nn
    n_active, n_fields = counts
    clock, nn_ns = timing  # int64 (2,) scratch for the clock; int64 (1,) accumulated NN time
    n = qpos.shape[0]
    for k in range(k0, k1):
        t = k * dt
        kernels.sinusoid(t, amp, omega, phase, offset, yd, yd_dot, yd_ddot)
        kernels.measure(qpos, qvel, noise_q[k], noise_qd[k], quant_q, quant_qd, qm, qdm)
        code = kernels.blf_errors(qm, qdm, yd, yd_dot, yd_ddot, lambda1, k1_, k2_, e1, alpha1, e2,
                                  alpha1_dot, xi, s, X)
        if code != 0:  # as BLFController._errors: no value of another instant in the breach row
            for i in range(n):
                tau[i] = math.nan
                tau_applied[i] = math.nan
                f_hat[i] = math.nan
                tau_r[i] = math.nan
                e3[i] = math.nan
                minv_e3[i] = math.nan
            kernels.plant_true_f(pm, pd, qfrc_passive, qfrc_bias, rhs, f)
            _row(k, t, rec, qpos, qvel, yd, yd_dot, yd_ddot, tau, f, e1, e2, e3, alpha1, xi, tau_r,
                 f_hat, minv_e3, qm, qdm, tau_applied, n_active, 0, n_fields, nf[0])
            return k + 1, code
        na = 0
        if kind == 1:
            t0 = kernels.monotonic_ns(clock)
            na = kernels.lwnn_evaluate(X, x_off, x_scale, centers, mu2, theta, nf, mu2_new, allocate,
                                       w_gen, xn, active, wbar, phi, f_hat)
            nn_ns[0] += kernels.monotonic_ns(clock) - t0
        kernels.blf_torque(nm, nd, nqpos, M, qm, e2, s, f_hat, lambda2, v, tau_r, e3_state, e3, tau,
                           xi, minv_e3, u, k3_, decay, k3dt)
        if kind == 1:
            t0 = kernels.monotonic_ns(clock)
            kernels.lwnn_update(theta, active, na, wbar, phi, xi, dt_eta, c_theta)
            nn_ns[0] += kernels.monotonic_ns(clock) - t0
        kernels.delay(ring, k, tau, tau_applied)
        kernels.plant_true_f(pm, pd, qfrc_passive, qfrc_bias, rhs, f)
        _row(k, t, rec, qpos, qvel, yd, yd_dot, yd_ddot, tau, f, e1, e2, e3, alpha1, xi, tau_r, f_hat,
             minv_e3, qm, qdm, tau_applied, n_active, na, n_fields, nf[0] if kind == 1 else 0)
        kernels.plant_step(pm, pd, ctrl, tau_applied, lo, hi, substeps, qfrc_applied, dist[k])
        for i in range(n):
            if not (math.isfinite(qpos[i]) and math.isfinite(qvel[i])):
                return k + 1, -1
    return k1, 0


class CompiledLoop:
    """Packs a Setup's arrays for :func:`closed_loop` once; :meth:`run` advances it."""

    def __init__(self, setup, recorder, tau, tau_applied, f, ref_sample, qm, qdm, n_active, n_fields):
        c, p, nom = setup.controller, setup.plant, setup.controller.nominal
        res = setup.resolved
        self.dt = res.control_dt
        self.substeps = res.cfg.sim.control_decimation
        self._keep = (p.model, p.data, nom.model, nom.data)  # pointers stay valid while held
        self.plant = (p.model._address, p.data._address, p.q, p.qd, p.ctrl, p.data.qfrc_bias,
                      p.data.qfrc_passive, p.tau_lo, p.tau_hi, np.zeros(p.n), f, p.data.qfrc_applied,
                      setup.disturbance)
        self.sensor = (setup.noise_q, setup.noise_qd, setup.quantum_q, setup.quantum_qd, qm, qdm,
                       setup.delay_ring, tau_applied)
        self.nominal = (nom.model._address, nom.data._address, nom.data.qpos, nom.M)
        amp, omega, phase, offset = setup.reference.sinusoid_params()
        r = ref_sample
        self.ref = (amp, omega, phase, offset, r.yd, r.yd_dot, r.yd_ddot)
        self.blf = (c.lambda1, c.k1, c.k2, c.k3, c.lambda2, c.decay, c.k3dt, c.e1, c.alpha1, c.e2,
                    c.alpha1_dot, c.xi, c.s, c.X, c.v, c.tau_r, c.e3_state, c.e3, tau, c.minv_e3, c.u,
                    c.f_hat)
        a = c.approximator
        if isinstance(a, LocallyWeightedNN):
            self.nn = (1, a.offset, a.scale, a.centers_buf, a.mu2, a.theta_buf, a.nf, a.mu**2,
                       a.allocate, a.w_gen, a.xn, a.active, a.wbar, a.phi, c.dt * a.eta, a.c_theta)
        else:  # f_hat = 0: typed placeholders so that one compiled specialisation serves both
            d = 2 * c.n
            self.nn = (0, np.zeros(d), np.ones(d), np.zeros((1, d)), np.ones(1), np.zeros((1, d + 1, c.n)),
                       np.zeros(1, dtype=np.int64), 1.0, False, 0.0, np.zeros(d),
                       np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros((1, d + 1)), 0.0, 1.0)
        b = recorder.buffers
        self.rec = (recorder.t,) + tuple(b[name] for name in REC_NAMES)
        self.counts = (n_active, n_fields)
        self.timing = (np.zeros(2, dtype=np.int64), np.zeros(1, dtype=np.int64))

    def run(self, k0: int, k1: int) -> tuple[int, int]:
        return closed_loop(k0, k1, self.dt, self.substeps, self.plant, self.sensor, self.nominal,
                           self.ref, self.blf, self.nn, self.rec, self.counts, self.timing)

    @property
    def nn_time_s(self) -> float:
        """Seconds spent in the NN (evaluate and update) so far."""
        return float(self.timing[1][0]) * 1e-9
