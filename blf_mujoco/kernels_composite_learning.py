"""Compiled kernels (numba) of Pan-Yu composite learning (approximators/composite_learning.py, (P2)-(P5)) for
the locally weighted NN, apart from :mod:`blf_mujoco.kernels` (which they build on) to keep each
module under the size the architecture test allows. Called from the Python engine (the LWNN's
update); no allocation per step (every scratch array is passed in)."""

from __future__ import annotations

import math

from numba import njit

from blf_mujoco.kernels import lwnn_update, prediction_accel, project_fields


@njit(cache=True, inline="always")
def _pd_above(A, s, L):
    """True iff A - s I is positive definite (A symmetric m x m): its Cholesky factorisation into
    the scratch ``L`` has only positive pivots."""
    m = A.shape[0]
    for i in range(m):
        for j in range(i + 1):
            acc = A[i, j] - (s if i == j else 0.0)
            for p in range(j):
                acc -= L[i, p] * L[j, p]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@njit(cache=True, inline="always")
def min_eig_sym(A, W):
    """The smallest eigenvalue of the symmetric ``A`` by cyclic Jacobi rotations on the scratch
    ``W`` (A is not changed): sweeps until the off-diagonal part is below 1e-15 of the norm."""
    m = A.shape[0]
    nrm = 0.0
    for i in range(m):
        for j in range(m):
            W[i, j] = A[i, j]
            nrm += A[i, j] * A[i, j]
    tol = 1e-30 * nrm
    for _ in range(60):
        off = 0.0
        for i in range(m):
            for j in range(i + 1, m):
                off += W[i, j] * W[i, j]
        if off <= tol:
            break
        for p in range(m - 1):
            for q in range(p + 1, m):
                apq = W[p, q]
                if apq == 0.0:
                    continue
                theta = (W[q, q] - W[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(m):  # W <- W J (columns p, q)
                    wrp, wrq = W[r, p], W[r, q]
                    W[r, p] = c * wrp - sn * wrq
                    W[r, q] = sn * wrp + c * wrq
                for r in range(m):  # W <- J^T W (rows p, q)
                    wpr, wqr = W[p, r], W[q, r]
                    W[p, r] = c * wpr - sn * wqr
                    W[q, r] = sn * wpr + c * wqr
    lo = W[0, 0]
    for i in range(1, m):
        if W[i, i] < lo:
            lo = W[i, i]
    return lo


@njit(cache=True)
def lwnn_update_learning(theta, active, na, wbar, phi, xi, dt_eta, c_theta, xn, centers, zf, Q, N, Qs, Ns,
                         smin, trs, stamp, stored, state, qd, qd_prev, a_f, b, b_f, y, alpha, inv_dt,
                         dt_kappa, log_g, phi_f, work, tmp):
    """Pan-Yu composite learning (P2)-(P5) of approximators/composite_learning.py for the locally weighted NN,
    one control period: the excitation of the active fields (lazily forgotten), the interval-
    excitation rule, the prediction-error term on every field with a stored pair, (29) on the
    active fields, the projection (30), and the filters advanced with this period's b and X_n."""
    n_out = xi.shape[0]
    m = phi.shape[1]
    prediction_accel(qd, qd_prev, a_f, alpha, inv_dt, state)  # (C1)
    step = state[0]
    ns = state[1]
    for c in range(n_out):
        y[c] = a_f[c] - b_f[c]
    g1 = math.exp(log_g)
    L, W = work[0], work[1]
    for a in range(na):  # (P2)-(P4) on the active fields
        k = active[a]
        if stamp[k] >= 0 and step > stamp[k]:
            dec = g1 if step - stamp[k] == 1 else math.exp(log_g * (step - stamp[k]))
            for r_ in range(m):
                for j in range(m):
                    Q[k, r_, j] *= dec
                for c in range(n_out):
                    N[k, r_, c] *= dec
        if stamp[k] < 0:  # first active: it has a pair from now on ((P4) while sigma_min is 0: t_e = t)
            stored[ns] = k
            ns += 1
        stamp[k] = step
        phi_f[0] = zf[0]
        for j in range(m - 1):
            phi_f[1 + j] = zf[1 + j] - centers[k, j] * zf[0]
        w = (1.0 - g1) * wbar[a]
        for r_ in range(m):
            wp = w * phi_f[r_]
            for j in range(m):
                Q[k, r_, j] += wp * phi_f[j]
            for c in range(n_out):
                N[k, r_, c] += wp * y[c]
        if smin[k] == 0.0:  # (P4): the current pair until sigma_min > 0, then the largest so far
            s = min_eig_sym(Q[k], W) if _pd_above(Q[k], 0.0, L) else 0.0
            keep = True
        elif _pd_above(Q[k], smin[k], L):  # sigma_min(Q_k) > sigma_k*: the eigenvalue itself
            s = min_eig_sym(Q[k], W)
            keep = s > smin[k]
        else:
            keep = False
        if keep:
            smin[k] = s if s > 0.0 else 0.0
            tr = 0.0
            for r_ in range(m):
                tr += Q[k, r_, r_]
                for j in range(m):
                    Qs[k, r_, j] = Q[k, r_, j]
                for c in range(n_out):
                    Ns[k, r_, c] = N[k, r_, c]
            trs[k] = tr
    for l_ in range(ns):  # (P5): -kappa (Q* theta - N*) on every field with a stored pair
        k = stored[l_]
        s_k = dt_kappa / (1.0 + dt_kappa * trs[k])
        for r_ in range(m):
            for c in range(n_out):
                acc = -Ns[k, r_, c]
                for j in range(m):
                    acc += Qs[k, r_, j] * theta[k, j, c]
                tmp[r_, c] = acc
        for r_ in range(m):
            for c in range(n_out):
                theta[k, r_, c] -= s_k * tmp[r_, c]
    lwnn_update(theta, active, na, wbar, phi, xi, dt_eta, c_theta)  # (29) and Proj (30) on the active
    project_fields(theta, stored, ns, c_theta)  # Proj (30) on the stored fields
    for c in range(n_out):  # the filters, with this period's b and X_n
        b_f[c] = alpha * b_f[c] + (1.0 - alpha) * b[c]
    zf[0] = alpha * zf[0] + (1.0 - alpha)
    for j in range(m - 1):
        zf[1 + j] = alpha * zf[1 + j] + (1.0 - alpha) * xn[j]
    state[0] = step + 1
    state[1] = ns

