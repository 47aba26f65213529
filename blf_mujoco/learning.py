"""Learning measured off the trajectory (``[metrics.learning]``, opt-in; docs/outputs.md,
"Learning off the trajectory").

At the end of every reference period (the loop's windows, :func:`blf_mujoco.metrics.period_window`)
the approximator is scored on a FIXED held-out set X_h over the constraint box
D = {abs(q - q_center) <= b1, abs(q') <= b2}: a full grid for n <= 2 joints, else a scrambled Halton
set drawn from the option's own seed (never the run's generator: the run's draws, and so the run,
are those of the same scenario without the option). Over X_h:

- **generalisation**: rms(f - f_hat) / rms(f), joints pooled, f the plant's true
  f = M^-1 (qfrc_passive - qfrc_bias) (the loop's ``f`` column, at the plant's model of that
  moment: a payload counts), and rms(f_u0 - f_hat) / rms(f_u0) with f_u0 = M_n^-1 (qfrc_passive -
  qfrc_bias): f_u = f + (M^-1 - M_n^-1) tau_a (docs/composite.md) at the torque that holds the state
  (q'' = 0, tau_a = qfrc_bias - qfrc_passive). Off the trajectory there is no tau_a; that torque is
  what a slow motion applies (f_u0 = f without model error);
- **the approximator's floor**: f_hat is linear in its parameters, f_hat(X) = Phi(X) theta (LWNN:
  Phi_k = wbar_k phi_k, eqs. 22-28; RBF: Phi = S(X)), so with the current receptive fields the best
  fit theta* = argmin ||Phi theta - f|| over X_h, subject to the projection box abs(theta) <= c_theta
  (30) where there is one (``scipy.optimize.lsq_linear``); reported: the best fit's ratio
  rms(f - Phi theta*) / rms(f) and the distance ||P (theta - theta*)|| / ||P theta*||, P the
  projection onto the directions X_h identifies (the row space of Phi: all of them when Phi has
  full column rank; the fraction is reported). P theta* is unique even where theta* is not;
- **excitation** over the period, from the recorded rows (no per-step hook in the loop): per field
  the Gram matrix G_k = sum dt Psi_k Psi_k^T of its regressor Psi_k = wbar_k phi_k at the NN's input
  X = [q_m, q'_m] (the fields that existed at that step: ``n_fields``), and its summary: fields
  visited (G_k != 0), fields with G_k of full rank (lambda_min > 1e-9 lambda_max: the field's local
  model is excited in every direction, Pan and Yu's interval excitation), and the median over the
  visited fields of lambda_min(G_k) / T, T the period (s). The RBF network's regressor S(X) is one
  "field" of N entries (every neuron is non-zero everywhere).

An approximator that exposes no linear form (a user's own; ``none``) is scored for generalisation
only (a deep copy of it is evaluated, so the run is untouched), and the metrics say so
(``learning_best_fit``).
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
from numba import njit

from blf_mujoco import resources

#: Relative tolerance of a full-rank Gram matrix (lambda_min > RANK_TOL lambda_max).
RANK_TOL = 1e-9
#: Entries of the design matrix Phi (held-out points x parameters per output) past which the
#: option is refused (the largest array of the least squares; 8 bytes each).
MAX_DESIGN = 20_000_000


# ----------------------------------------------------------------------------- the held-out set
def grid_size(points: int, dim: int) -> int:
    """Points per input of the held-out grid: the largest m >= 2 with m^dim <= points."""
    m = max(2, int(math.floor(points ** (1.0 / dim) + 1e-9)))
    while m > 2 and m**dim > points:
        m -= 1
    return m


def held_out_set(b1, b2, q_center, points: int, seed: int) -> tuple[np.ndarray, str]:
    """The held-out inputs X_h = [q, q'] (rows) over D, and a description: a full grid of
    :func:`grid_size` points per input for n <= 2 joints (box edges included), else ``points``
    points of a scrambled Halton sequence of ``seed`` (its own generator)."""
    b1, b2, qc = (np.asarray(a, dtype=float) for a in (b1, b2, q_center))
    n = b1.shape[0]
    d = 2 * n
    if n <= 2:
        m = grid_size(points, d)
        axis = np.linspace(-1.0, 1.0, m)
        u = np.stack([g.ravel() for g in np.meshgrid(*([axis] * d), indexing="ij")], axis=1)
        what = f"grid {m}^{d}"
    else:
        from scipy.stats import qmc

        u = 2.0 * qmc.Halton(d, scramble=True, seed=np.random.default_rng(seed)).random(points) - 1.0
        what = f"halton {points}, seed {seed}"
    return np.concatenate([qc + b1 * u[:, :n], b2 * u[:, n:]], axis=1), what


def true_targets(plant_model, nominal_model, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(f, f_u0) at each row of X (rad/s^2): f = M^-1 (qfrc_passive - qfrc_bias) of the plant's
    model (ground truth, scoring only, from a data of its own: the plant's is not touched) and
    f_u0 = M_n^-1 (qfrc_passive - qfrc_bias), the nominal model's reading of the same forces."""
    n = plant_model.nv
    dp, dn = mujoco.MjData(plant_model), mujoco.MjData(nominal_model)
    f, fu0 = np.zeros((len(X), n)), np.zeros((len(X), n))
    rhs, out = np.zeros((1, n)), np.zeros((1, n))
    for j, x in enumerate(X):
        dp.qpos[:], dp.qvel[:] = x[:n], x[n:]
        mujoco.mj_fwdPosition(plant_model, dp)
        mujoco.mj_fwdVelocity(plant_model, dp)
        rhs[0] = dp.qfrc_passive - dp.qfrc_bias
        mujoco.mj_solveM(plant_model, dp, out, rhs)
        f[j] = out[0]
        dn.qpos[:] = x[:n]
        mujoco.mj_fwdPosition(nominal_model, dn)
        mujoco.mj_solveM(nominal_model, dn, out, rhs)
        fu0[j] = out[0]
    return f, fu0


# ----------------------------------------------------------------------------- linear forms
class LinearForm:
    """f_hat(X) = Phi(X) theta of a known approximator, read from its public attributes."""

    kind: str
    bound: float | None  # the projection box abs(theta) <= bound, or None

    def design(self, X: np.ndarray) -> np.ndarray:  # (P, p): p parameters per output
        raise NotImplementedError

    def theta(self) -> np.ndarray:  # (p, n), the current parameters (a copy)
        raise NotImplementedError


class LWNNForm(LinearForm):
    """The locally weighted NN, eqs. (22)-(28): Phi_k(X) = wbar_k(X) [1, x - c_k], x normalised."""

    kind = "lwnn"

    def __init__(self, net):
        self.net = net
        self.bound = float(net.c_theta)

    def design(self, X):
        net = self.net
        N, d = int(net.nf[0]), net.n_in
        xn = (X - net.offset) / net.scale
        diff = xn[:, None, :] - net.centers_buf[None, :N]  # (P, N, d)
        r2 = np.einsum("pkd,pkd->pk", diff, diff)
        mu2 = net.mu2[:N]
        w = np.where(r2 < mu2, (1.0 - r2 / mu2) ** 2, 0.0)  # (23)
        wsum = w.sum(axis=1, keepdims=True)
        wbar = np.divide(w, wsum, out=np.zeros_like(w), where=wsum > 0)  # (24); 0 outside every field
        phi = np.concatenate([np.ones((len(X), N, 1)), diff], axis=2)  # (22)
        return (wbar[:, :, None] * phi).reshape(len(X), N * (d + 1))

    def theta(self):
        net = self.net
        N = int(net.nf[0])
        return net.theta_buf[:N].reshape(N * (net.n_in + 1), net.n_out).copy()


class RBFForm(LinearForm):
    """The Gaussian RBF network: Phi(X) = S(X), S_k = exp(-||x - c_k||^2 / b^2)."""

    kind = "rbf"

    def __init__(self, net):
        self.net = net
        self.bound = None if net.c_w is None else float(net.c_w)

    def design(self, X):
        net = self.net
        xn = (X - net.offset) / net.scale
        diff = xn[:, None, :] - net.centers_buf[None, : net.nf]
        return np.exp(-np.einsum("pkd,pkd->pk", diff, diff) / net.width**2)

    def theta(self):
        return self.net.W_buf[: self.net.nf].copy()


def linear_form(approximator) -> LinearForm | None:
    """The linear form of the package's LWNN and RBF network (their exact types: a subclass may
    evaluate otherwise), else None."""
    from blf_mujoco.approximators.lwnn import LocallyWeightedNN
    from blf_mujoco.approximators.rbf import GaussianRBF

    if type(approximator) is LocallyWeightedNN:
        return LWNNForm(approximator)
    if type(approximator) is GaussianRBF:
        return RBFForm(approximator)
    return None


def best_fit(Phi: np.ndarray, F: np.ndarray, bound: float | None) -> np.ndarray:
    """theta* (p, n): per output, argmin ||Phi theta - F[:, c]|| with abs(theta) <= bound
    (``scipy.optimize.lsq_linear``), or the minimum-norm least squares without a bound."""
    p, n = Phi.shape[1], F.shape[1]
    if p == 0:
        return np.zeros((0, n))
    if bound is None:
        return np.linalg.lstsq(Phi, F, rcond=None)[0]
    from scipy.optimize import lsq_linear

    out = np.zeros((p, n))
    for c in range(n):
        out[:, c] = lsq_linear(Phi, F[:, c], bounds=(-bound, bound), method="trf", tol=1e-12,
                               lsmr_tol="auto", max_iter=2000).x
    return out


def row_space(Phi: np.ndarray) -> np.ndarray:
    """An orthonormal basis (rows) of the row space of Phi (numpy's rank tolerance)."""
    if Phi.shape[1] == 0:
        return np.zeros((0, 0))
    _, s, vt = np.linalg.svd(Phi, full_matrices=False)
    tol = s[0] * max(Phi.shape) * np.finfo(float).eps if s.size else 0.0
    return vt[s > tol]


def identified_distance(Phi: np.ndarray, theta: np.ndarray, theta_star: np.ndarray,
                        vr: np.ndarray | None = None) -> tuple[float, float]:
    """(||P (theta - theta*)|| / ||P theta*||, rank(Phi) / p), P the orthogonal projection onto the
    row space of Phi (the parameter directions the held-out set identifies; ``vr``: its basis, from
    :func:`row_space`); NaN where P theta* = 0 (no field covers a held-out point, or the best fit is
    0 there)."""
    p = Phi.shape[1]
    if p == 0:
        return math.nan, math.nan
    vr = row_space(Phi) if vr is None else vr
    num, den = np.linalg.norm(vr @ (theta - theta_star)), np.linalg.norm(vr @ theta_star)
    return (float(num / den) if den > 0 else math.nan), len(vr) / p  # NaN: nothing identified


def _ratio(err: np.ndarray, ref: np.ndarray) -> float:
    den = float(np.sum(ref * ref))
    return math.sqrt(float(np.sum(err * err)) / den) if den > 0 else math.nan


# ----------------------------------------------------------------------------- excitation
@njit(cache=True, inline="always")
def _row_input(row, cq, cqd, cnf, cfh, offset, scale, xn):
    """The NN's normalised input of one record row into xn = (X - offset) / scale, X = [q_m, q'_m],
    and the row's field count; -1 (xn untouched) for a row where f_hat is NaN (skipped)."""
    if cfh >= 0 and not (row[cfh] == row[cfh]):
        return -1
    n = offset.shape[0] // 2
    for j in range(offset.shape[0]):
        xn[j] = (row[(cq + j) if j < n else (cqd + j - n)] - offset[j]) / scale[j]
    return int(row[cnf])


@njit(cache=True, inline="always")
def _dist2(xn, centers, k):
    """||xn - c_k||^2."""
    acc = 0.0
    for j in range(xn.shape[0]):
        diff = xn[j] - centers[k, j]
        acc += diff * diff
    return acc


@njit(cache=True)
def _lwnn_gram(rows, cq, cqd, cnf, cfh, dt, offset, scale, centers, mu2, G, wk, ak):
    """G_k += dt Psi_k Psi_k^T, Psi_k = wbar_k [1, x - c_k], over the rows (the NN's input
    X = [q_m, q'_m]; fields k < n_fields of the row; rows where f_hat is NaN skipped)."""
    d = offset.shape[0]
    xn, psi = np.empty(d), np.empty(d + 1)  # once per block of rows
    for r in range(rows.shape[0]):
        N = _row_input(rows[r], cq, cqd, cnf, cfh, offset, scale, xn)
        if N < 0:
            continue
        na = 0
        wsum = 0.0
        for k in range(N):
            acc = _dist2(xn, centers, k)
            if acc < mu2[k]:
                w = (1.0 - acc / mu2[k]) ** 2
                ak[na] = k
                wk[na] = w
                na += 1
                wsum += w
        for a in range(na):
            k = ak[a]
            g = wk[a] / wsum
            psi[0] = g
            for i in range(d):
                psi[1 + i] = g * (xn[i] - centers[k, i])
            for i in range(d + 1):
                for j in range(d + 1):
                    G[k, i, j] += dt * psi[i] * psi[j]


@njit(cache=True)
def _rbf_gram(rows, cq, cqd, cnf, cfh, dt, offset, scale, centers, inv_b2, G, s):
    """G += dt S S^T over the rows, S_k = exp(-||x - c_k||^2 / b^2) for k < n_fields (RBF)."""
    xn = np.empty(offset.shape[0])  # once per block of rows
    for r in range(rows.shape[0]):
        N = _row_input(rows[r], cq, cqd, cnf, cfh, offset, scale, xn)
        if N < 0:
            continue
        for k in range(N):
            s[k] = math.exp(-_dist2(xn, centers, k) * inv_b2)
        for i in range(N):
            for j in range(N):
                G[0, i, j] += dt * s[i] * s[j]


def gram_summary(G: np.ndarray, T: float) -> tuple[int, int, float]:
    """(fields visited, fields of full rank, median lambda_min / T over the visited) of the Grams
    G (fields, m, m) of a period of T seconds; NaN median where none was visited."""
    visited = np.flatnonzero(np.abs(G).reshape(len(G), -1).max(axis=1) > 0) if len(G) else np.zeros(0, int)
    if not len(visited):
        return 0, 0, math.nan
    lam = np.linalg.eigvalsh(G[visited])  # ascending, per field
    lo, hi = lam[:, 0], lam[:, -1]
    full = int(np.sum(lo > RANK_TOL * hi))
    return len(visited), full, float(np.median(np.maximum(lo, 0.0)) / T) if T > 0 else math.nan


# ----------------------------------------------------------------------------- the scorer
class LearningScorer:
    """The per-period learning metrics of one run (built by :func:`scorer_for`; fed by the loop:
    :meth:`bind` once, :meth:`rows` with each stretch of record rows, :meth:`close` at the end of
    each period)."""

    def __init__(self, setup, approximator, cfg):
        res = setup.resolved
        self.setup, self.approx = setup, approximator
        self.X, self.what = held_out_set(res.b1, res.b2, res.q_center, cfg.points, cfg.seed)
        self.events = bool(list(setup.payload.steps()))  # the plant's model changes: f per period
        self._targets()
        self.form = linear_form(approximator)
        self.dt = res.control_dt
        self.out: dict[str, list] = {k: [] for k in ("f", "fu0", "floor", "dist", "ident", "visited", "full",
                                                     "lam")}
        self._G = self._work = None
        self._fit = None  # (fields, Phi, theta*, row space) of the last least squares
        if self.form is not None:
            net = self.form.net
            d = net.n_in
            cap = net.capacity
            if self.form.kind == "lwnn":
                self._G = np.zeros((cap, d + 1, d + 1))
                self._work = (np.zeros(cap), np.zeros(cap, dtype=np.int64))
            elif cap <= MAX_RBF_GRAM:
                self._G = np.zeros((1, cap, cap))
                self._work = np.zeros(cap)
        self.cols = None

    def _targets(self) -> None:
        self.f, self.fu0 = true_targets(self.setup.plant.model, self.setup.nominal.model, self.X)

    def bind(self, layout) -> None:
        """The columns of the record rows (:class:`blf_mujoco.recording.Layout`)."""
        sl = layout.slices
        need = ("q_meas", "qd_meas", "n_fields")
        self.cols = None if any(k not in sl for k in need) else (
            sl["q_meas"].start, sl["qd_meas"].start, sl["n_fields"],
            sl["f_hat"].start if "f_hat" in sl else -1)

    def rows(self, rows: np.ndarray) -> None:
        """Add record rows of the current period to the excitation sums (block-wise, compiled)."""
        if self._G is None or self.cols is None or not len(rows):
            return
        net = self.form.net
        cq, cqd, cnf, cfh = self.cols
        if self.form.kind == "lwnn":
            _lwnn_gram(rows, cq, cqd, cnf, cfh, self.dt, net.offset, net.scale, net.centers_buf, net.mu2,
                       self._G, *self._work)
        else:
            _rbf_gram(rows, cq, cqd, cnf, cfh, self.dt, net.offset, net.scale, net.centers_buf,
                      1.0 / net.width**2, self._G, self._work)

    def close(self, steps: int) -> None:
        """The end of a period of ``steps`` control periods: score the approximator now."""
        if self.events:
            self._targets()
        o = self.out
        if self.form is not None:
            fields = int(self.form.net.nf[0]) if self.form.kind == "lwnn" else self.form.net.nf
            if self.events or self._fit is None or self._fit[0] != fields:
                # Phi, theta* and the row space change only with the fields (online allocation) or f
                # (a payload): a fixed layout solves the least squares once per run
                Phi = self.form.design(self.X)
                self._fit = (fields, Phi, best_fit(Phi, self.f, self.form.bound), row_space(Phi))
            _, Phi, star, vr = self._fit
            theta = self.form.theta()
            f_hat = Phi @ theta
            o["floor"].append(_ratio(self.f - Phi @ star, self.f))
            dist, ident = identified_distance(Phi, theta, star, vr)
            o["dist"].append(dist)
            o["ident"].append(ident)
            if self._G is not None:
                if self.form.kind == "lwnn":
                    v, full, lam = gram_summary(self._G[: int(self.form.net.nf[0])], steps * self.dt)
                else:
                    N = self.form.net.nf
                    v, full, lam = gram_summary(self._G[:, :N, :N], steps * self.dt)
                o["visited"].append(v)
                o["full"].append(full)
                o["lam"].append(lam)
                self._G[:] = 0.0
        else:  # generalisation only: a copy evaluated (the run's approximator untouched)
            probe = copy.deepcopy(self.approx)
            f_hat = np.zeros_like(self.f)
            for j, x in enumerate(self.X):
                probe.evaluate(np.ascontiguousarray(x), f_hat[j])
        o["f"].append(_ratio(self.f - f_hat, self.f))
        o["fu0"].append(_ratio(self.fu0 - f_hat, self.fu0))

    def result(self) -> dict:
        o = self.out
        m = {"learning_set": self.what, "learning_points": len(self.X),
             "learning_f_ratio_by_period": list(o["f"]), "learning_f_u0_ratio_by_period": list(o["fu0"])}
        if self.form is None:
            kind = type(self.approx).__name__
            m["learning_best_fit"] = (f"unavailable: {kind} exposes no linear form f_hat = Phi theta "
                                      f"(generalisation only)")
            m["excitation_regressor"] = "unavailable: no regressor known"
            return m
        m["learning_best_fit"] = (f"least squares over the held-out set, abs(theta) <= {self.form.bound:g}"
                                  if self.form.bound is not None else
                                  "least squares over the held-out set (no projection bound: minimum norm)")
        m["learning_floor_ratio_by_period"] = list(o["floor"])
        m["learning_theta_distance_by_period"] = list(o["dist"])
        m["learning_identified_fraction_by_period"] = list(o["ident"])
        if self._G is None:
            m["excitation_regressor"] = f"unavailable: more than {MAX_RBF_GRAM} neurons"
            return m
        m["excitation_regressor"] = ("per field: wbar_k phi_k" if self.form.kind == "lwnn"
                                     else "the network's S(X), one field")
        m["excitation_fields_visited_by_period"] = list(o["visited"])
        m["excitation_fields_full_rank_by_period"] = list(o["full"])
        m["excitation_lambda_min_median_by_period"] = list(o["lam"])
        return m

    def copy(self) -> "LearningScorer":
        """A copy whose lists and sums are its own (a snapshot of a run that goes on)."""
        c = copy.copy(self)
        c.out = {k: list(v) for k, v in self.out.items()}
        if self._G is not None:
            c._G = self._G.copy()
        return c


#: Most RBF neurons whose Gram (N x N, N^2 per recorded row) the excitation measure accumulates.
MAX_RBF_GRAM = 1000

KEY = "metrics.learning"


def check(setup) -> None:
    """Refuse ``[metrics.learning]`` (one line naming the key, before the run) for a reference
    without a period, or a held-out design matrix (points x parameters per output) or Grams beyond
    the bounds."""
    cfg = setup.resolved.cfg.metrics.learning
    if cfg is None:
        return
    scn = setup.resolved.scenario
    if not setup.reference.period():
        raise scn.error(KEY, "is scored at the end of each reference period; this reference has none")
    form = linear_form(getattr(setup.controller, "approximator", None))
    if form is None:
        return
    net, n = form.net, setup.resolved.n
    params = net.capacity * (net.n_in + 1) if form.kind == "lwnn" else net.capacity
    points = grid_size(cfg.points, 2 * n) ** (2 * n) if n <= 2 else cfg.points
    if points * params > MAX_DESIGN:
        raise scn.error(f"{KEY}.points", f"{points} held-out points x {params} parameters per output = "
                                         f"{points * params} design entries, more than {MAX_DESIGN}")
    gram = net.capacity * (net.n_in + 1) ** 2 if form.kind == "lwnn" else min(net.capacity, MAX_RBF_GRAM) ** 2
    from blf_mujoco.errors import ConfigValueError

    try:
        resources.check_bytes(f"{KEY}.points", resources.WORD * (4 * points * params + gram),
                              f"the design matrix of {points} held-out points")
    except ConfigValueError as exc:
        raise scn.error(exc.key, exc.message) from None


def scorer_for(setup, approximator) -> LearningScorer | None:
    """The scorer of ``[metrics.learning]`` (checked by :func:`check` when the run was built), or
    None (the option off, or no approximator: :func:`no_approximator` says so in the metrics)."""
    cfg = setup.resolved.cfg.metrics.learning
    if cfg is None or approximator is None or not setup.reference.period():
        return None
    return LearningScorer(setup, approximator, cfg)


def no_approximator() -> dict:
    """The learning metrics of a controller that has no approximator (the option on)."""
    return {"learning_best_fit": "unavailable: the controller has no approximator"}
