"""The maxima and bounds behind ``blf-mujoco check`` (docs/feasibility.md): the reference bounds of
Assumption 3, the worst f_hat the projection (30) allows, the lower bound of eps (26), A_r of (34)
sampled from below and bounded from above, the torque the reference needs, and the sampled-data gains
of the e1-e2 and e2-e3 loops over a sub-level set of V."""

from __future__ import annotations

import itertools
import math

import numpy as np

from blf_mujoco import resources, scenario
from blf_mujoco.errors import ConfigValueError, ScenarioError

#: omega dt above this is flagged. docs/errata.md#o1 saw the loop go unstable as omega dt -> 1;
#: two_link_sine went unstable at omega dt = 0.21 (2 kHz) and ran at 0.11 (4 kHz).
OMEGA_DT_WARN = 0.15
#: The e2 loop's own rate a = lambda2 + xi'/2 under the zero-order hold of one control period:
#: e2 <- (1 - a dt) e2, linearised, decays without overshoot while a dt <= 1 (stable up to 2).
E2_RATE_DT_MAX = 1.0
#: Most random samples of ``check --samples``: the bound is evaluated sample by sample (one M(q)
#: each), 7.8 us a sample on the one-link arm (4e6 samples: 31 s), so about 10 s at most.
MAX_SAMPLES = 1_000_000
#: float64 entries held at once per sample and joint (the sampled points, the evaluator's arrays,
#: X and the f_hat bound): 16 measured on the one-link arm (4e6 samples: 500 MB), 40 with a margin.
SAMPLE_WORDS_PER_JOINT = 40


def check_samples(samples: int, n: int, source: str) -> None:
    """``--samples``: at most :data:`MAX_SAMPLES`, and their arrays within the memory limit
    (:mod:`blf_mujoco.resources`); a :class:`ScenarioError` naming ``source`` and ``--samples`` if not."""
    if samples > MAX_SAMPLES:
        raise ScenarioError(source, "--samples", f"at most {MAX_SAMPLES} samples (about 10 s of sampling on the "
                                             f"one-link arm), got {samples}")
    try:
        resources.check_bytes("--samples", resources.WORD * SAMPLE_WORDS_PER_JOINT * n * samples,
                              f"{samples} samples on a {n}-joint arm")
    except ConfigValueError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None




def reference_bounds(res: scenario.Resolved, setup) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """A (about q_center), Y, Y2 = bounds of abs(y_d - q_c), abs(y_d'), abs(y_d'') over all t."""
    ref = res.reference
    qc = res.q_center
    if ref.kind == "sinusoid":
        a, w, off = (np.asarray(x, dtype=float) for x in (ref.amplitude, ref.omega, ref.offset))
        return np.abs(off - qc) + np.abs(a), np.abs(a * w), np.abs(a) * w**2, "closed form"
    if ref.kind == "setpoint":
        v = np.asarray(ref.value, dtype=float)
        z = np.zeros(res.n)
        return np.abs(v - qc), z, z, "closed form"
    # A kind with a closed form (waypoints, tables: every segment, however short), else sampled.
    ext = setup.reference.extremes(res.cfg.sim.t_end, qc)
    if ext is not None and np.isfinite(ext[0]).all() and np.isfinite(ext[2]).all():
        return ext[0], ext[2], setup.reference.peak_acceleration(res.cfg.sim.t_end), "closed form, every segment"
    from blf_mujoco.references import RefSample

    s = RefSample(res.n)
    A, Y, Y2 = np.zeros(res.n), np.zeros(res.n), np.zeros(res.n)
    for t in np.linspace(0.0, res.cfg.sim.t_end, 20001):
        setup.reference.sample(float(t), s)
        A = np.maximum(A, np.abs(s.yd - qc))
        Y = np.maximum(Y, np.abs(s.yd_dot))
        Y2 = np.maximum(Y2, np.abs(s.yd_ddot))
    return A, Y, Y2, "sampled over the horizon"


class Evaluator:
    """abs(tau_r,i) at the worst f_hat the approximator's bound allows, for batches of samples."""

    def __init__(self, setup, g, fbound):
        self.nominal = setup.nominal
        self.g = g
        self.fbound = fbound  # (S, 2n) -> (S, n) bound on abs(f_hat), or None (no bound)
        self.n = setup.resolved.n

    def __call__(self, e1, e2, yd, yd1, yd2) -> np.ndarray:
        g = self.g
        q = yd + e1
        qd = e2 + yd1 - g["lambda1"] * e1
        g1 = g["k1"] ** 2 - e1**2
        g2 = g["k2"] ** 2 - e2**2
        xi = e2 / g2
        a1d = yd2 - g["lambda1"] * (e2 - g["lambda1"] * e1)
        s = 0.5 * xi - a1d + g2 * e1 / g1
        u = -g["lambda2"] * e2 - s
        F = self.fbound(np.concatenate([q, qd], axis=1))
        out = np.empty_like(u)
        for r in range(len(u)):
            M = self.nominal.update(q[r])
            out[r] = np.abs(M @ u[r]) + np.abs(M) @ F[r]
        return out


def lwnn_fbound(p, n):
    """LWNN (28) with every entry of theta_k in [-c, c]: abs(f_hat_j) <= c sum_k wbar_k ||phi_k||_1 <= c (1 + sqrt(2n) mu),
    since sum_k wbar_k = 1 and an active field has ||x - c_k||_2 < mu (normalised units). Valid for
    any layout, the online one included."""
    c = p["c_theta"] * (1.0 + math.sqrt(2 * n) * p["mu"])
    return lambda X: np.full((len(X), n), c), c


def nn_terms(setup, approx_table: dict, n: int):
    """(f_hat bound function, NN term of V(0) bound, c/2, note) for the scenario's approximator."""
    kind = approx_table.get("kind")
    approx = setup.controller.approximator
    if kind == "none":
        return (lambda X: np.zeros((len(X), n))), 0.0, 0.0, "f_hat = 0: no NN term"
    if kind == "lwnn":
        fb, _ = lwnn_fbound(approx_table, n)
        online = approx_table.get("layout") == "online"
        N = int(approx_table.get("capacity", approx.n_neurons)) if online else approx.n_neurons
        P = N * (2 * n + 1) * n
        c, eta = approx_table["c_theta"], approx_table["eta"]
        note = (f"{N} fields x {(2 * n + 1) * n} parameters, abs(theta*) <= c_theta = {c:g}, theta(0) = 0"
                + ("; online layout: N is the capacity" if online else ""))
        return fb, P * c * c / (2 * eta), 2 * P * c * c / eta, note
    if kind == "rbf":
        cw = approx_table.get("c_w")
        if cw is None:
            return None, math.inf, math.inf, "RBF without projection (c_w unset): W and f_hat have no a-priori bound"
        N = approx.n_neurons
        P = N * n
        gamma = approx_table["gamma"]
        return (approx.output_bound, P * cw * cw / (2 * gamma), 2 * P * cw * cw / gamma,
                f"{N} neurons x {n} weights, abs(W*) <= c_w = {cw:g}, W(0) = 0")
    bound = getattr(approx, "output_bound", None)
    return bound, math.inf, math.inf, f"no a-priori bound known for approximator {kind!r}"


def max_tau_r(ev: Evaluator, ranges, rng, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Sampled max of abs(tau_r,i) over the box ``ranges`` (5 arrays of (lo, hi) per joint), refined
    coordinate-wise around the best points; returns (max per joint, the arg max rows)."""
    n = ev.n
    lo = np.stack([r[0] for r in ranges])  # (5, n)
    hi = np.stack([r[1] for r in ranges])
    Z = rng.uniform(lo, hi, size=(samples, 5, n))
    nv = 5 * n
    if nv <= 12:
        signs = np.array(list(itertools.product((0.0, 1.0), repeat=nv))).reshape(-1, 5, n)
    else:
        signs = rng.integers(0, 2, size=(4096, 5, n)).astype(float)
    Z = np.concatenate([Z, lo + signs * (hi - lo)])

    def ev_z(Z):
        return ev(*(Z[:, v, :] for v in range(5)))

    vals = ev_z(Z)
    best = vals.max(axis=0)
    arg = Z[vals.argmax(axis=0)]  # (n, 5, n)
    steps = np.linspace(-0.5, 0.5, 17)
    for i in range(n):
        for z in Z[np.argsort(vals[:, i])[-8:]]:
            # Coordinate ascent on joint i's own five variables, the window shrinking around the best.
            z = z.copy()
            width = hi[:, i] - lo[:, i]
            for _ in range(8):
                for v in range(5):
                    cand = np.repeat(z[None], len(steps) + 1, axis=0)
                    cand[1:, v, i] = np.clip(z[v, i] + steps * width[v], lo[v, i], hi[v, i])
                    cv = ev_z(cand)[:, i]
                    k = int(np.argmax(cv))
                    z = cand[k]
                    if cv[k] > best[i]:
                        best[i] = cv[k]
                        arg[i] = z
                width = width * 0.35
    return best, arg


def upper_tau_r(setup, g, e1m, e2m, A, Y2, Fmax, rng, samples) -> np.ndarray:
    """Triangle-inequality bound: abs(tau_r,i) <= sum_j max_q abs(M_ij) (U_j + F_j), with
    U_j >= abs(-lambda2 e2 - s) term by term (max abs(M_ij) over sampled q)."""
    k1, k2, l1, l2 = g["k1"], g["k2"], g["lambda1"], g["lambda2"]
    xi = e2m / (k2**2 - e2m**2)
    U = l2 * e2m + 0.5 * xi + Y2 + l1 * e2m + l1**2 * e1m + k2**2 * e1m / (k1**2 - e1m**2)
    res = setup.resolved
    lo, hi = res.q_center - A - e1m, res.q_center + A + e1m
    Q = rng.uniform(lo, hi, size=(samples, res.n))
    if res.n <= 10:
        Q = np.concatenate([Q, np.array(list(itertools.product(*zip(lo, hi))))])
    Mabs = np.zeros((res.n, res.n))
    for q in Q:
        Mabs = np.maximum(Mabs, np.abs(setup.nominal.update(q)))
    return Mabs @ (U + Fmax)

# ------------------------------------------------------------------------------- eps (26) from below
def f_nominal(setup, X: np.ndarray) -> np.ndarray:
    """f(X) = M^-1 (passive - bias) of the controller's nominal model (rad/s^2), one row per row of
    X = [q, q'] (the sign of NOTES.md: q'' = f + M^-1 tau)."""
    nom, n = setup.nominal, setup.resolved.n
    b, p = np.zeros(n), np.zeros(n)
    out = np.empty((len(X), n))
    for r, x in enumerate(X):
        M = nom.dynamics(x[:n], x[n:], b, p)
        out[r] = np.linalg.solve(M, p - b)
    return out


def _box_points(lo: np.ndarray, hi: np.ndarray, rng, samples: int) -> np.ndarray:
    """Random points of the box, its vertices (up to 12 dimensions) and the 3-level grid
    {lo, centre, hi} (up to 8 dimensions: the centre of each face, where a term like -q' - 4.9 cos q
    of the one-link arm is largest)."""
    d = len(lo)
    pts = [rng.uniform(lo, hi, size=(samples, d)), [(lo + hi) / 2]]
    if d <= 8:
        levels = np.stack([lo, (lo + hi) / 2, hi])  # (3, d)
        idx = np.array(list(itertools.product(range(3), repeat=d)))
        pts.append(levels[idx, np.arange(d)])
    elif d <= 12:
        pts.append(np.array(list(itertools.product(*zip(lo, hi)))))
    return np.concatenate(pts)


def _ascend(fun, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, rounds: int = 6) -> tuple[float, np.ndarray]:
    """Coordinate ascent of the scalar ``fun`` (rows -> values) from x0 inside [lo, hi], the window
    shrinking around the best point: a better point than sampling alone, still a value at a point
    (so a max found this way stays a bound from below)."""
    steps = np.linspace(-0.5, 0.5, 17)
    x, best = x0.copy(), float(fun(x0[None])[0])
    width = hi - lo
    for _ in range(rounds):
        for v in range(len(x)):
            cand = np.repeat(x[None], len(steps), axis=0)
            cand[:, v] = np.clip(x[v] + steps * width[v], lo[v], hi[v])
            val = fun(cand)
            k = int(np.argmax(val))
            if val[k] > best:
                best, x = float(val[k]), cand[k]
        width = width * 0.35
    return best, x


def eps_lower_bound(setup, fbound, lo: np.ndarray, hi: np.ndarray, rng, samples: int) -> dict:
    """A lower bound of eps (26) over D = [lo, hi] (X = [q, q']).

    The best f_hat the approximator can reach stays inside its projection box: abs(f_hat_i(X)) <=
    F_i(X) (:func:`lwnn_fbound`, the RBF's ``output_bound``). Where f(X) (nominal model) is larger,
    no theta* in the box represents it, and by (27) abs(f_i - f_hat*_i) <= eps, so

        eps >= sup_D (abs(f_i(X)) - F_i(X))   per joint i,     eps >= sup_D (||f(X)|| - ||F(X)||),

    evaluated at points (sampled, vertices and face centres of D, coordinate ascent from the best):
    values at points, so each stays a lower bound. With F = 0 (f_hat = 0) it is sup ||f|| itself.
    Without a bound on f_hat (an RBF network without projection) it is 0."""
    n = setup.resolved.n
    X = _box_points(lo, hi, rng, samples)
    f = f_nominal(setup, X)
    sup_f = np.abs(f).max(axis=0)
    if fbound is None:
        return {"sup_f": list(sup_f), "sup_f_hat": [math.inf] * n, "per_joint": [0.0] * n, "lower": 0.0,
                "at": [list(X[int(np.argmax(np.abs(f[:, i])))]) for i in range(n)]}
    F = fbound(X)
    excess = np.abs(f) - F
    per_joint, at = [], []
    for i in range(n):
        def fun(rows, i=i):
            return np.abs(f_nominal(setup, rows)[:, i]) - fbound(rows)[:, i]
        best, x = -math.inf, X[0]
        for r in np.argsort(excess[:, i])[-3:]:
            v, xr = _ascend(fun, X[r], lo, hi)
            if v > best:
                best, x = v, xr
        per_joint.append(best)
        at.append(list(x))
        sup_f[i] = max(sup_f[i], best + float(fbound(x[None])[0, i]))
    norm = float(np.max(np.linalg.norm(f, axis=1) - np.linalg.norm(F, axis=1)))
    sup_fhat = F.max(axis=0)
    return {"sup_f": [float(v) for v in sup_f], "sup_f_hat": [float(v) for v in sup_fhat],
            "per_joint": [max(0.0, float(v)) for v in per_joint], "lower": max(0.0, norm, *per_joint),
            "at": at}


# ------------------------------------------------------------------------ the reference and its torque
def reference_path(setup, points: int = 2000) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t, y_d, y_d', y_d'' at ``points`` instants over the horizon, each (points, n) but t."""
    from blf_mujoco.references import RefSample

    res = setup.resolved
    s = RefSample(res.n)
    t = np.linspace(0.0, res.cfg.sim.t_end, points)
    out = np.empty((3, points, res.n))
    for r, tr in enumerate(t):
        setup.reference.sample(float(tr), s)
        out[0, r], out[1, r], out[2, r] = s.yd, s.yd_dot, s.yd_ddot
    return t, out[0], out[1], out[2]


def reference_torque(setup, path) -> tuple[np.ndarray, np.ndarray]:
    """max over t of abs(tau_ref,i(t)) = abs(M(y_d) y_d'' + bias(y_d, y_d') - passive(y_d, y_d')) (N m),
    the torque the nominal model needs to follow y_d exactly, and the instant of each max (s)."""
    t, yd, yd1, yd2 = path
    n = setup.resolved.n
    b, p = np.zeros(n), np.zeros(n)
    tau = np.empty_like(yd)
    for r in range(len(t)):
        M = setup.nominal.dynamics(yd[r], yd1[r], b, p)
        tau[r] = M @ yd2[r] + b - p
    k = np.abs(tau).argmax(axis=0)
    return np.abs(tau).max(axis=0), t[k]


# -------------------------------------------------------------------------- sampled-data gains (O1)
def xi_gain(e2: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """d xi / d e2 = (k2^2 + e2^2) / (k2^2 - e2^2)^2 (1/(rad/s)), of xi = e2/(k2^2 - e2^2) (11): 1/k2^2
    at e2 = 0, growing without bound towards the barrier."""
    return (k2**2 + e2**2) / (k2**2 - e2**2) ** 2


def omega_23(Minv: np.ndarray, k2, k3, e2, e3) -> float:
    """The e2-e3 loop's local frequency (rad/s) at (q, e2, e3): e2' contains M^-1 e3 and, by (19) as
    integrated (artanh coordinates, controllers/blf.py), e3 moves by -(k3^2 - e3^2) M^-1 xi, so
    linearised omega^2 = lambda_max(diag(k3^2 - e3^2) M^-1 diag(xi'(e2)) M^-1), i.e. omega is the
    largest singular value of diag(sqrt(xi'(e2))) M^-1 diag(sqrt(k3^2 - e3^2)). At e = 0 it is
    sqrt(lambda_max(K2^-1 M^-1 K3^2 M^-1 K2^-1)), (k3/k2)/M for one joint."""
    A = np.sqrt(xi_gain(e2, k2))[:, None] * Minv * np.sqrt(k3**2 - e3**2)[None, :]
    return float(np.linalg.norm(A, 2))


def omega_max(setup, g, Q, e2) -> tuple[float, np.ndarray]:
    """max over the rows q of Q of :func:`omega_23` at e2 (per joint) and e3 = 0 (rad/s), and the q."""
    best, at = -1.0, Q[0]
    z = np.zeros(len(g["k2"]))
    for q in Q:
        w = omega_23(np.linalg.inv(setup.nominal.update(q)), g["k2"], g["k3"], e2, z)
        if w > best:
            best, at = w, q
    return best, at


def omega_12(k1, k2, e1, e2) -> np.ndarray:
    """The e1-e2 loop's local frequency per joint (rad/s): e1' = e2 - lambda1 e1 exactly, and e2'
    contains -(k2^2 - e2^2) e1/(k1^2 - e1^2) (from s, (13)), whose gain in e1 is
    (k2^2 - e2^2)(k1^2 + e1^2)/(k1^2 - e1^2)^2: k2/k1 squared at e = 0."""
    return np.sqrt((k2**2 - e2**2) * (k1**2 + e1**2) / (k1**2 - e1**2) ** 2)


def e2_rate(lambda2: float, k2, e2) -> np.ndarray:
    """The e2 loop's own rate per joint (1/s): e2' contains -lambda2 e2 - xi/2 ((12), (13)), gain
    lambda2 + xi'(e2)/2."""
    return lambda2 + 0.5 * xi_gain(e2, k2)
