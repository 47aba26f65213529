"""Compiled kernels (numba) shared by the Python and the compiled closed loop.

Every piece of per-step arithmetic of the BLF controller, the locally weighted NN, the reference
and the plant step lives here once. The Python objects (:class:`~blf_mujoco.controllers.blf.BLFController`,
:class:`~blf_mujoco.approximators.lwnn.LocallyWeightedNN`, :class:`~blf_mujoco.references.analytic.Sinusoid`)
call these kernels one by one; the compiled loop of :mod:`blf_mujoco.loop` calls the very same
kernels inside one compiled function, so both engines compute identical numbers.

MuJoCo is reached from compiled code through its C API: the shared library that the ``mujoco``
Python package ships (the same library the bindings use, so model and data pointers from
``MjModel._address`` / ``MjData._address`` are valid) is loaded into numba's linker and its
functions are declared by name. Every kernel is cached on disk (``__pycache__``), so only the first
process ever pays the compilation.
"""

from __future__ import annotations

import glob
import math
import os

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import njit, types
from numba.extending import intrinsic


def libmujoco_path() -> str:
    """The MuJoCo shared library that the ``mujoco`` package ships (and its bindings loaded)."""
    folder = os.path.dirname(mujoco.__file__)
    candidates = sorted(glob.glob(os.path.join(folder, "libmujoco.so*"))
                        + glob.glob(os.path.join(folder, "libmujoco*.dylib"))
                        + glob.glob(os.path.join(folder, "mujoco*.dll")))
    if not candidates:
        raise ImportError(f"MuJoCo's shared library was not found in {folder}")
    return candidates[0]


# Make MuJoCo's symbols visible to numba's linker, then declare the C functions by name: calls
# resolve at load time, so the compiled kernels can be cached on disk. Pointers travel as
# integers (MjModel._address, MjData._address, ndarray.ctypes.data).
llvm.load_library_permanently(libmujoco_path())
_md = types.void(types.intp, types.intp)
mj_step = types.ExternalFunction("mj_step", _md)
mj_step1 = types.ExternalFunction("mj_step1", _md)
mj_step2 = types.ExternalFunction("mj_step2", _md)
mj_kinematics = types.ExternalFunction("mj_kinematics", _md)
mj_comPos = types.ExternalFunction("mj_comPos", _md)
mj_crb = types.ExternalFunction("mj_crb", _md)
mj_factorM = types.ExternalFunction("mj_factorM", _md)
mj_fullM = types.ExternalFunction("mj_fullM", types.void(types.intp, types.intp, types.uintp))
mj_solveM = types.ExternalFunction(
    "mj_solveM", types.void(types.intp, types.intp, types.uintp, types.uintp, types.intc))

# The monotonic clock, for timing the NN's share of a compiled step (about 25 ns a read).
_clock_gettime = types.ExternalFunction("clock_gettime", types.intc(types.intc, types.uintp))
_CLOCK_MONOTONIC = 1


@njit(cache=True, inline="always")
def monotonic_ns(buf):
    """Nanoseconds of CLOCK_MONOTONIC; ``buf`` is an int64 array of 2 (struct timespec)."""
    _clock_gettime(_CLOCK_MONOTONIC, buf.ctypes.data)
    return buf[0] * 1_000_000_000 + buf[1]


# ------------------------------------------------------------------------------------ borrowed arrays
@intrinsic
def borrowed(typingctx, x):
    """``x`` (an array, or a named tuple of arrays and scalars, nested) whose arrays carry no
    reference count: the same data, shape and strides with a NULL meminfo, so that numba's
    increments and decrements on them (every array an inlined kernel takes, every ``.ctypes``)
    do nothing. Inside a compiled call that owns the originals' lifetime (they are its arguments,
    held by the caller), nothing else changes. :func:`blf_mujoco.phases.run` borrows its records
    once per call: 44 atomic increments and as many decrements a step on Panda before, 1 after
    (``python bench/increfs.py``, docs/speed.md)."""

    def codegen(context, builder, sig, args):
        return _borrow(context, builder, sig.args[0], args[0])

    return x(x), codegen


def _borrow(context, builder, typ, value):
    if isinstance(typ, types.Array):
        src = context.make_array(typ)(context, builder, value=value)
        out = context.make_array(typ)(context, builder)
        context.populate_array(out, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                               meminfo=None, parent=None)
        return out._getvalue()
    if isinstance(typ, types.BaseTuple):
        items = [_borrow(context, builder, t, builder.extract_value(value, i)) for i, t in enumerate(typ)]
        return context.make_tuple(builder, typ, items)
    context.nrt.incref(builder, typ, value)  # anything else is passed on as a new reference
    return value


_Z_MAX = 18.0  # tanh(18) = 1 - 4.6e-16 < 1 in double precision


@njit(cache=True, inline="always")
def clip(x, lo, hi):
    """x clamped to [lo, hi] (a motor's ctrlrange); NaN stays NaN."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


# ------------------------------------------------------------------------------------ reference
@njit(cache=True, inline="always")
def sinusoid(t, amp, omega, phase, offset, yd, yd_dot, yd_ddot):
    """y_d = offset + amp sin(omega t + phase) and its two derivatives (rad, rad/s, rad/s^2)."""
    for i in range(amp.shape[0]):
        a = omega[i] * t + phase[i]
        s = math.sin(a)
        c = math.cos(a)
        yd[i] = offset[i] + amp[i] * s
        yd_dot[i] = amp[i] * omega[i] * c
        yd_ddot[i] = -amp[i] * omega[i] * omega[i] * s


@njit(cache=True, inline="always")
def sinusoid_block(k0, dt, amp, omega, phase, offset, yd, yd_dot, yd_ddot):
    """:func:`sinusoid` at t = (k0 + i) dt into row i of the (B, n) blocks."""
    for i in range(yd.shape[0]):
        sinusoid((k0 + i) * dt, amp, omega, phase, offset, yd[i], yd_dot[i], yd_ddot[i])


# ------------------------------------------------------------------------------------ BLF law
@njit(cache=True, inline="always")
def blf_errors(q, qd, yd, yd_dot, yd_ddot, lambda1, k1, k2, hold, quad, e1, alpha1, e2, alpha1_dot, xi, s, X):
    """e1, alpha1 (6), e2, alpha1', xi (11), s (13) and the NN input X = [q, q'].

    Returns 0, or 1 + i if |e1_i| >= k1_i, or 1 + n + i if |e2_i| >= k2_i (also for NaN): the
    first barrier reached, where the law is undefined (a *breakdown*, docs/errata.md#e8).

    ``hold`` = 0 (the paper's reading: the run stops there): on a breach the signals that the law no
    longer defines at this instant are set to NaN (alpha1, e2 for an e1 breach; alpha1', xi, s for
    both), so that no value of another instant is recorded.

    0 < ``hold`` < 1 (the declared fallback that keeps the run going, ``sim.on_breakdown =
    "continue"``): the barrier terms are evaluated at the errors held at ``hold`` times their
    barrier, e_held = sign(e) hold k where abs(e) >= k, so that xi, s and the torque stay defined
    (and bounded: xi <= hold / ((1 - hold^2) k2)); e1 and e2 themselves are recorded as they are.
    The code still says which barrier was reached first at this step.

    ``quad``: (3,) bool, the layers (e1, e2, e3) whose log barrier is replaced by the quadratic
    V_i = e_i^2 / (2 k_i^2) (controllers/blf.py, "Barrier ablations"): there D_i = k_i^2 - e_i^2 of
    (11) and (13) is k_i^2, the layer has no barrier (no code for it, nothing held) and its error
    enters as it is. All False: the paper's law, the same arithmetic as before the flag.
    """
    n = q.shape[0]
    quad1 = quad[0]
    quad2 = quad[1]
    code = 0
    for i in range(n):
        e1[i] = q[i] - yd[i]
        if code == 0 and not quad1 and not abs(e1[i]) < k1[i]:
            code = 1 + i
    if code != 0 and hold == 0.0:
        alpha1[:] = math.nan
        e2[:] = math.nan
        alpha1_dot[:] = math.nan
        xi[:] = math.nan
        s[:] = math.nan
        return code
    for i in range(n):
        e1h = e1[i] if quad1 else _held(e1[i], k1[i], hold)
        alpha1[i] = yd_dot[i] - lambda1[i] * e1h
        e2[i] = qd[i] - alpha1[i]
        if code == 0 and not quad2 and not abs(e2[i]) < k2[i]:
            code = 1 + n + i
    if code != 0 and hold == 0.0:
        alpha1_dot[:] = math.nan
        xi[:] = math.nan
        s[:] = math.nan
        return code
    for i in range(n):
        e1h = e1[i] if quad1 else _held(e1[i], k1[i], hold)
        e2h = e2[i] if quad2 else _held(e2[i], k2[i], hold)
        alpha1_dot[i] = yd_ddot[i] - lambda1[i] * (qd[i] - yd_dot[i])
        g2 = k2[i] * k2[i] if quad2 else k2[i] * k2[i] - e2h * e2h  # D2 of (11), (13)
        g1 = k1[i] * k1[i] if quad1 else k1[i] * k1[i] - e1h * e1h  # D1 of (13)
        xi[i] = e2h / g2
        s[i] = 0.5 * xi[i] - alpha1_dot[i] + g2 * e1h / g1
        X[i] = q[i]
        X[n + i] = qd[i]
    return code


@njit(cache=True, inline="always")
def _held(e, k, hold):
    """e where abs(e) < k; else sign(e) hold k (the fallback's barrier argument); NaN stays NaN."""
    if abs(e) < k or hold == 0.0:
        return e
    if e > 0.0:
        return hold * k
    if e < 0.0:
        return -hold * k
    return e  # NaN


@njit(cache=True, inline="always")
def nominal_mass_matrix(m, d, qpos, q, M):
    """M(q) of the nominal model (kg m^2) into M, and its factorisation inside d."""
    for i in range(q.shape[0]):
        qpos[i] = q[i]
    mj_kinematics(m, d)
    mj_comPos(m, d)
    mj_crb(m, d)
    mj_factorM(m, d)
    mj_fullM(m, d, M.ctypes.data)


@njit(cache=True, inline="always")
def blf_torque(m, d, qpos, M, q, e2, s, f_hat, lambda2, v, tau_r, e3_state, e3, tau,
               xi, minv_e3, u, k3, decay, k3dt, quad3, tau_d, tau_c, minv_tau, rhs3, sol3):
    """tau_r (12), tau = tau_r + e3 (19), then e3 advanced by one period (exact split of (19)).

    The nominal model is evaluated at q (M into ``M``). One solve with its factorisation gives, for
    the three right-hand sides at once (``rhs3``, ``sol3``: (3, n) scratch): u = M^-1 xi for the e3
    update, ``minv_e3`` = M^-1 e3 for scoring, and ``minv_tau`` = M_n^-1 tau_a (rad/s^2), tau_a =
    ``tau_c`` = clip(tau, -tau_d, tau_d): the input acceleration of the nominal model
    (approximators/composite.py; the metrics' f_u). MuJoCo solves each column as it solves one
    alone (``mj_solveM`` with n = 3), so the numbers are those of three solves.

    e3 over one period: exact decay, then the exact barrier map e3 <- k3 tanh(artanh(e3/k3) - k3 u dt);
    with ``quad3`` (the quadratic V3 = e3^2 / (2 k3^2): D3 = k3^2 - e3^2 of (19) is k3^2) the
    second map is the exact solution of the linear e3' = -k3^2 u, e3 <- e3 - k3^2 u dt, and e3 is
    unbounded.
    """
    n = q.shape[0]
    nominal_mass_matrix(m, d, qpos, q, M)
    for i in range(n):
        v[i] = -lambda2 * e2[i] - f_hat[i] - s[i]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += M[i, j] * v[j]
        tau_r[i] = acc
        e3[i] = e3_state[i]
        tau[i] = tau_r[i] + e3[i]
        tau_c[i] = clip(tau[i], -tau_d[i], tau_d[i])
        rhs3[0, i] = e3[i]
        rhs3[1, i] = xi[i]
        rhs3[2, i] = tau_c[i]
    mj_solveM(m, d, sol3.ctypes.data, rhs3.ctypes.data, 3)
    for i in range(n):
        minv_e3[i] = sol3[0, i]
        u[i] = sol3[1, i]
        minv_tau[i] = sol3[2, i]
    if quad3:
        for i in range(n):
            e3_state[i] = e3_state[i] * decay - k3[i] * k3dt[i] * u[i]
        return
    for i in range(n):
        z = math.atanh(e3_state[i] * decay / k3[i]) - k3dt[i] * u[i]
        if z > _Z_MAX:
            z = _Z_MAX
        elif z < -_Z_MAX:
            z = -_Z_MAX
        e3_state[i] = k3[i] * math.tanh(z)


# ------------------------------------------------------------------------------------ LWNN
@njit(cache=True, inline="always")
def lwnn_evaluate(X, offset, scale, centers, mu2, theta, nf, mu2_new, allocate, w_gen,
                  xn, active, wbar, phi, out):
    """f_hat(X) of the locally weighted NN (21)-(28) into ``out``; returns the number of active fields.

    Only the ``nf[0]`` allocated fields are searched (a contiguous array, no Python objects).
    If ``allocate`` and no field has w > w_gen and capacity is left, a field is added at X whose
    local model starts as the constant current prediction, so f_hat does not jump.
    The active indices, normalised weights and regressors are left in active/wbar/phi for the
    update.
    """
    d = X.shape[0]
    n_out = out.shape[0]
    for j in range(d):
        xn[j] = (X[j] - offset[j]) / scale[j]
    N = nf[0]
    na = 0
    wsum = 0.0
    wmax = 0.0
    for k in range(N):
        acc = 0.0
        for j in range(d):
            diff = xn[j] - centers[k, j]
            acc += diff * diff
        if acc < mu2[k]:
            r = 1.0 - acc / mu2[k]
            w = r * r  # (23)
            active[na] = k
            wbar[na] = w
            na += 1
            wsum += w
            if w > wmax:
                wmax = w
    for c in range(n_out):
        out[c] = 0.0
    for a in range(na):
        k = active[a]
        phi[a, 0] = 1.0
        for j in range(d):
            phi[a, 1 + j] = xn[j] - centers[k, j]  # (22)
        wa = wbar[a] / wsum  # (24)
        wbar[a] = wa
        for c in range(n_out):
            acc = 0.0
            for r_ in range(d + 1):
                acc += theta[k, r_, c] * phi[a, r_]
            out[c] += wa * acc  # (28)
    if allocate and wmax < w_gen and N < centers.shape[0]:
        for j in range(d):
            centers[N, j] = xn[j]
        mu2[N] = mu2_new
        for r_ in range(d + 1):
            for c in range(n_out):
                theta[N, r_, c] = 0.0
        for c in range(n_out):
            theta[N, 0, c] = out[c]  # continuous: the new field predicts what the others did
        nf[0] = N + 1
        # Re-normalise with the new field (w = 1 at its own centre); f_hat is unchanged.
        total = wsum + 1.0
        for a in range(na):
            wbar[a] = wbar[a] * wsum / total
        active[na] = N
        wbar[na] = 1.0 / total
        phi[na, 0] = 1.0
        for j in range(d):
            phi[na, 1 + j] = 0.0
        na += 1
    return na


@njit(cache=True, inline="always")
def anti_windup(xi, tau, tau_d, enabled, out):
    """The learning signal the approximator's update gets: xi, with the joints whose commanded
    torque is beyond tau_d (the motor clamps it) set to 0 when ``enabled`` (conditional integration:
    no learning from a torque that was not applied). Returns the number of joints masked."""
    masked = 0
    for i in range(xi.shape[0]):
        if enabled and not abs(tau[i]) <= tau_d[i]:
            out[i] = 0.0
            masked += 1
        else:
            out[i] = xi[i]
    return masked


@njit(cache=True, inline="always")
def project_fields(theta, fields, count, c_theta):
    """Proj (30) on the fields ``fields[:count]``: each entry of theta_k clipped to +-c_theta."""
    for l_ in range(count):
        k = fields[l_]
        for r_ in range(theta.shape[1]):
            for c in range(theta.shape[2]):
                th = theta[k, r_, c]
                if th > c_theta:
                    theta[k, r_, c] = c_theta
                elif th < -c_theta:
                    theta[k, r_, c] = -c_theta


@njit(cache=True, inline="always")
def lwnn_update(theta, active, na, wbar, phi, xi, dt_eta, c_theta):
    """theta_k += dt eta wbar_k phi_k xi^T for the active fields, then Proj (30) as a clip."""
    n_out = xi.shape[0]
    rows = phi.shape[1]
    for a in range(na):
        k = active[a]
        g = dt_eta * wbar[a]
        for r_ in range(rows):
            gp = g * phi[a, r_]
            for c in range(n_out):
                th = theta[k, r_, c] + gp * xi[c]
                if th > c_theta:
                    th = c_theta
                elif th < -c_theta:
                    th = -c_theta
                theta[k, r_, c] = th


# ------------------------------------------------------------------------------------ composite adaptation (Slotine-Li)
@njit(cache=True, inline="always")
def prediction_accel(qd, qd_prev, a_f, alpha, inv_dt, state):
    """(C1) of approximators/composite.py: q''_f = a q''_f + (1 - a) (q' - q'_prev) / dt, from the
    velocity alone (at the first period q'_prev = q', so q''_f stays 0)."""
    first = state[0] == 0
    for i in range(qd.shape[0]):
        if first:
            qd_prev[i] = qd[i]
        a_f[i] = alpha * a_f[i] + (1.0 - alpha) * (qd[i] - qd_prev[i]) * inv_dt
        qd_prev[i] = qd[i]


@njit(cache=True, inline="always")
def lwnn_update_composite(theta, active, na, wbar, phi, xi, dt_eta, c_theta, psi_f, last, live, state,
                          qd, qd_prev, a_f, b, b_f, eps, alpha, inv_dt, dt_gain, horizon):
    """The composite update (C1)-(C4) of approximators/composite.py for the locally weighted NN.

    The regressor of output c is Psi[k, r] = wbar_k phi_k[r] (eq. 28 is theta^T Psi); its filter
    ``psi_f`` is kept for the "live" fields (those active in the last ``horizon`` periods; the
    others' filtered regressor is below 1.5e-8 of its last value and is dropped). The paper's term
    (29) updates the active fields, the prediction-error term the live ones, and the projection (30)
    clips the sum. ``state`` = [periods seen, live fields]."""
    n_out = xi.shape[0]
    rows = phi.shape[1]
    prediction_accel(qd, qd_prev, a_f, alpha, inv_dt, state)
    step = state[0]
    nlive = state[1]
    for c in range(n_out):  # (C3)
        eps[c] = a_f[c] - b_f[c]
    nrm = 1.0
    for l_ in range(nlive):
        k = live[l_]
        for r_ in range(rows):
            p = psi_f[k, r_]
            nrm += p * p
            for c in range(n_out):
                eps[c] -= theta[k, r_, c] * p
    g = dt_gain / nrm  # (C4): the normalised prediction-error step, on the live fields
    for l_ in range(nlive):
        k = live[l_]
        for r_ in range(rows):
            gp = g * psi_f[k, r_]
            for c in range(n_out):
                theta[k, r_, c] += gp * eps[c]
    lwnn_update(theta, active, na, wbar, phi, xi, dt_eta, c_theta)  # (29) and Proj (30) on the active
    project_fields(theta, live, nlive, c_theta)  # Proj (30) on the live fields (a no-op on the active ones)
    # (C2): advance the filters with this period's b and Psi
    for c in range(n_out):
        b_f[c] = alpha * b_f[c] + (1.0 - alpha) * b[c]
    for l_ in range(nlive):
        k = live[l_]
        for r_ in range(rows):
            psi_f[k, r_] *= alpha
    for a in range(na):
        k = active[a]
        if last[k] < 0:
            live[nlive] = k
            nlive += 1
        last[k] = step
        w = (1.0 - alpha) * wbar[a]
        for r_ in range(rows):
            psi_f[k, r_] += w * phi[a, r_]
    l_ = 0
    while l_ < nlive:  # forget the fields unvisited for `horizon` periods
        k = live[l_]
        if step - last[k] > horizon:
            for r_ in range(rows):
                psi_f[k, r_] = 0.0
            last[k] = -1
            nlive -= 1
            live[l_] = live[nlive]
        else:
            l_ += 1
    state[0] = step + 1
    state[1] = nlive


@njit(cache=True)
def param_change(p, prev):
    """(||p - prev||, ||p||), 2-norms over every entry summed in order, then prev = p: the
    per-period parameter change of the loop (blf_mujoco/loop.py), without a temporary and without
    BLAS (whose threads, woken for a long vector, compete with the loop for the cores)."""
    a, b = p.reshape(p.size), prev.reshape(prev.size)
    dsq = 0.0
    psq = 0.0
    for i in range(a.shape[0]):
        x = a[i]
        d = x - b[i]
        dsq += d * d
        psq += x * x
        b[i] = x
    return math.sqrt(dsq), math.sqrt(psq)


# ------------------------------------------------------------------------------------ injection
@njit(cache=True, inline="always")
def measure(q, qd, nq, nqd, quant_q, quant_qd, qm, qdm):
    """What the controller measures: q_m = Q(q + n_q), q'_m = Q(q' + n_qd), Q rounding to a quantum."""
    for i in range(q.shape[0]):
        x = q[i] + nq[i]
        if quant_q[i] > 0.0:
            x = quant_q[i] * np.round(x / quant_q[i])
        qm[i] = x
        v = qd[i] + nqd[i]
        if quant_qd[i] > 0.0:
            v = quant_qd[i] * np.round(v / quant_qd[i])
        qdm[i] = v


@njit(cache=True, inline="always")
def delay(ring, k, tau, out):
    """Actuation delay of ring.shape[0] - 1 periods: out = tau of period k - d (0 before that)."""
    slots = ring.shape[0]
    for i in range(tau.shape[0]):
        ring[k % slots, i] = tau[i]
    src = k - (slots - 1)
    for i in range(tau.shape[0]):
        out[i] = ring[src % slots, i] if src >= 0 else 0.0


# ------------------------------------------------------------------------------------ plant
@njit(cache=True, inline="always")
def plant_true_f(m, d, qfrc_passive, qfrc_bias, rhs, f):
    """f = M^-1 (qfrc_passive - qfrc_bias) at the state of the last mj_step1 (ground truth);
    ``rhs``: (n,) scratch."""
    for i in range(f.shape[0]):
        rhs[i] = qfrc_passive[i] - qfrc_bias[i]
    mj_solveM(m, d, f.ctypes.data, rhs.ctypes.data, 1)


@njit(cache=True, inline="always")
def plant_f_accel(m, d, qfrc_passive, qfrc_bias, tau_applied, lo, hi, rhs2, sol2, f, qdd):
    """f as :func:`plant_true_f` and q'' = f + M^-1 tau_a without the disturbance, tau_a =
    clip(tau_applied, lo, hi), with the plant's factorisation at the state of the last mj_step1
    (ground truth, scoring only): one solve for both right-hand sides (``rhs2``, ``sol2``: (2, n)
    scratch), each column solved as alone."""
    n = f.shape[0]
    for i in range(n):
        rhs2[0, i] = qfrc_passive[i] - qfrc_bias[i]
        rhs2[1, i] = clip(tau_applied[i], lo[i], hi[i])
    mj_solveM(m, d, sol2.ctypes.data, rhs2.ctypes.data, 2)
    for i in range(n):
        f[i] = sol2[0, i]
        qdd[i] = sol2[1, i] + f[i]


@njit(cache=True, inline="always")
def plant_solve_row(m, d, src, row, rhs, out):
    """out = M^-1 src[row] with the plant's true M, factorised at the state of the last mj_step1
    (ground truth, scoring only): ``minv_e3_true`` = M^-1 e3, what e3 adds to the true q''
    (q'' = f + M^-1 (tau_r + e3), eq. 1 with the torque of (19)). ``rhs``: (n,) scratch; ``src``
    is read by element (no row view)."""
    for i in range(out.shape[0]):
        rhs[i] = src[row, i]
    mj_solveM(m, d, out.ctypes.data, rhs.ctypes.data, 1)


@njit(cache=True, inline="always")
def plant_step(m, d, ctrl, tau, lo, hi, substeps, qfrc_applied, disturbance, r):
    """ctrl = clip(tau, lo, hi), qfrc_applied = row r of the disturbance block; mj_step2;
    substeps - 1 plain steps; mj_step1 for the next period."""
    for i in range(tau.shape[0]):
        qfrc_applied[i] = disturbance[r, i]
        ctrl[i] = clip(tau[i], lo[i], hi[i])
    mj_step2(m, d)
    for _ in range(substeps - 1):
        mj_step(m, d)
    mj_step1(m, d)


# ------------------------------------------------------------------------------------ leakage
@njit(cache=True, inline="always")
def leak_factor(xi, kind, dt_eta_sigma):
    """exp(-r), the exact flow of the leakage of approximators/leakage.py over one period:
    r = dt eta sigma (``kind`` 1, sigma-modification (L1)) or dt eta sigma ||xi|| (``kind`` 2,
    e-modification (L2)); 1 for ``kind`` 0."""
    if kind == 0:
        return 1.0
    r = dt_eta_sigma
    if kind == 2:
        acc = 0.0
        for c in range(xi.shape[0]):
            acc += xi[c] * xi[c]
        r *= math.sqrt(acc)
    return math.exp(-r)


@njit(cache=True, inline="always")
def lwnn_leak(theta, nf, xi, kind, dt_eta_sigma):
    """theta_k <- exp(-r) theta_k for every allocated field (``nf[0]`` of them), before the
    gradient step of (29): the leakage (L1)/(L2) of approximators/leakage.py."""
    if kind == 0:
        return
    g = leak_factor(xi, kind, dt_eta_sigma)
    if g == 1.0:
        return
    for k in range(nf[0]):
        for r_ in range(theta.shape[1]):
            for c in range(theta.shape[2]):
                theta[k, r_, c] *= g

