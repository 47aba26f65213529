"""The locally weighted online NN of sect. 3.2, eqs. (21)-(30).

Receptive field k has centre c_k, radius mu_k and a local linear model theta_k of shape
(2n + 1) x n:

    w_k(X)   = (1 - (||X - c_k|| / mu_k)^2)^2   if ||X - c_k|| <= mu_k, else 0        (23)
    wbar_k   = w_k / sum_j w_j                                                         (24)
    phi_k(X) = [1, (X - c_k)]                                                          (22)
    f_hat(X) = sum_k wbar_k theta_k^T phi_k                                            (28)
    theta_k' = Proj(eta wbar_k phi_k xi^T)                                             (29)
    Proj: each entry of theta_k stops at -c_theta or +c_theta                          (30)

The projection (30) is elementwise, so Omega_k is the box |theta_k,ij| <= c_theta. The discrete
update is an Euler step followed by clipping to the box, which is exactly (30) for a step that
would leave it: an entry at the bound with an outward push stays at the bound.

Where no w_k is non-zero (X outside every field) wbar is 0/0; there f_hat is defined as 0 and
the update does nothing.

Options (not in the paper, each off by default, each under the same projection (30)):

- ``composite``: Slotine-Li *composite adaptation*, (29) plus a normalised gradient step on the
  instantaneous filtered prediction error (approximators/composite.py, (C1)-(C4); docs/composite.md);
- ``composite_learning``: Pan-Yu *composite learning*, (29) plus -kappa (Q_k theta_k - N_k) with the
  excitation of each field integrated and kept by the interval-excitation rule
  (approximators/composite_learning.py, (P1)-(P5)); Python engine only;
- ``leakage``: sigma- or e-modification of (29) (approximators/leakage.py, (L1)-(L2)).

The input may be normalised: X_n = (X - offset) / scale, with scale the constraint box
(b1, b2) and offset its centre, so that a radius has the same meaning on every arm. The paper's
one-link arm has b1 = b2 = 1 and centre 0, where normalised and raw coordinates coincide.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from blf_mujoco import kernels, kernels_composite_learning, resources
from blf_mujoco.approximators.base import Approximator
from blf_mujoco.approximators.composite import CompositeParams, PredictionFilter, check
from blf_mujoco.approximators.composite_learning import CompositeLearningParams, LearningState, learning_bytes
from blf_mujoco.approximators.composite_learning import check as check_learning
from blf_mujoco.approximators.layouts import fixed_centers
from blf_mujoco.approximators.leakage import LeakageParams, leak_code
from blf_mujoco.approximators.registry import ApproximatorContext, register_approximator
from blf_mujoco.errors import ConfigValueError
from blf_mujoco.schema import PositiveFloat, StrictModel
from blf_mujoco.views import NNView, composite_view


def paper13_centers() -> np.ndarray:
    """The 13 centres of sect. 4: the grid {-1, 0, 1}^2 plus (+-0.5, +-0.5)."""
    grid = [[a, b] for b in (1.0, 0.0, -1.0) for a in (-1.0, 0.0, 1.0)]
    extra = [[-0.5, 0.5], [0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]
    return np.array(grid + extra)


class LocallyWeightedNN(Approximator):
    """Locally weighted NN (eqs. 21-30), with fixed centres or fields allocated online.

    Storage is preallocated for ``capacity`` fields; the first ``n_fields`` are in use. With
    ``w_gen`` set, a new field (radius mu) is placed at the current normalised X whenever no
    allocated field has w_k(X) > w_gen and capacity is left (as LWPR does); its local model starts
    as the constant current prediction, so f_hat is continuous at the allocation. Each step only
    the active fields (w_k > 0) are evaluated and updated. The arithmetic is in
    :mod:`blf_mujoco.kernels` (shared with the compiled loop).
    """

    def __init__(
        self,
        centers: np.ndarray,
        n_out: int,
        mu: float,
        eta: float,
        c_theta: float,
        offset: np.ndarray | None = None,
        scale: np.ndarray | None = None,
        capacity: int | None = None,
        w_gen: float | None = None,
        n_in: int | None = None,
        composite: CompositeParams | None = None,
        dt: float | None = None,
        leakage: LeakageParams | None = None,
        composite_learning: CompositeLearningParams | None = None,
    ):
        centers = np.asarray(centers, dtype=float)
        if centers.size == 0:
            if n_in is None:
                raise ValueError("n_in is needed when starting without centres")
            centers = centers.reshape(0, n_in)
        N0, d = centers.shape
        self.n_in = d
        self.n_out = n_out
        self.mu = float(mu)  # radius of every field (normalised X units)
        if self.mu <= 0:
            raise ValueError("mu must be positive")
        self.eta = float(eta)  # learning rate of (29)
        self.c_theta = float(c_theta)  # projection bound of (30)
        self.leak_kind, self.leak_sigma = leak_code(leakage)  # (L1)-(L2) of approximators/leakage.py
        self.capacity = int(capacity) if capacity is not None else N0
        if self.capacity < max(N0, 1):
            raise ValueError("capacity must hold the initial centres and at least one field")
        self.w_gen = float(w_gen) if w_gen is not None else 0.0
        self.allocate = w_gen is not None
        self.offset = np.zeros(d) if offset is None else np.asarray(offset, dtype=float)
        self.scale = np.ones(d) if scale is None else np.asarray(scale, dtype=float)
        C = self.capacity
        self.centers_buf = np.zeros((C, d))
        self.centers_buf[:N0] = centers
        self.mu2 = np.full(C, self.mu**2)
        self.theta_buf = np.zeros((C, d + 1, n_out))  # theta_k, (2n+1) x n each
        self.nf = np.array([N0], dtype=np.int64)  # fields in use (array: the kernels update it)
        # Work arrays, reused every step.
        self.xn = np.zeros(d)
        self.active = np.zeros(C, dtype=np.int64)
        self.wbar = np.zeros(C)
        self.phi = np.zeros((C, d + 1))
        self.na = 0
        # Composite adaptation: the prediction filter and each field's filtered regressor (C2).
        if (composite is not None or composite_learning is not None) and dt is None:
            raise ValueError("composite adaptation and composite learning need the control period dt")
        if composite is not None and composite_learning is not None:
            raise ValueError("composite adaptation and composite learning are two updates: give one")
        self.composite = PredictionFilter(composite, n_out, dt) if composite is not None else None
        # Composite learning (approximators/composite_learning.py): its state also takes observe(q', b).
        self.learning = (LearningState(composite_learning, C, d + 1, n_out, dt)
                         if composite_learning is not None else None)
        if self.learning is not None:
            self.composite = self.learning
        rows = C if composite is not None else 1
        self.psi_f = np.zeros((rows, d + 1))
        self.last = np.full(rows, -1, dtype=np.int64)  # last period each field was active; -1: not live
        self.live = np.zeros(rows, dtype=np.int64)  # the fields with a live filtered regressor

    @property
    def centers(self) -> np.ndarray:
        return self.centers_buf[: self.nf[0]]

    @property
    def theta(self) -> np.ndarray:
        return self.theta_buf[: self.nf[0]]

    # -------------------------------------------------------------- the maths
    def weights(self, X: np.ndarray) -> np.ndarray:
        """Normalised weights wbar_k(X) for all allocated k (zeros where no field covers X)."""
        self.evaluate(X, np.zeros(self.n_out))
        out = np.zeros(self.nf[0])
        out[self.active[: self.na]] = self.wbar[: self.na]
        return out

    def evaluate(self, X: np.ndarray, out: np.ndarray) -> np.ndarray:
        self.na = kernels.lwnn_evaluate(X, self.offset, self.scale, self.centers_buf, self.mu2,
                                        self.theta_buf, self.nf, self.mu**2, self.allocate,
                                        self.w_gen, self.xn, self.active, self.wbar, self.phi, out)
        return out

    def observe(self, qd: np.ndarray, b: np.ndarray) -> None:
        """Composite adaptation or learning: the measured q' (rad/s) and b = M_n^-1 tau_a (rad/s^2) of this period."""
        self.composite.observe(qd, b)

    def update(self, xi: np.ndarray, dt: float) -> None:
        if self.leak_kind:  # (L1)/(L2): the leakage's exact flow over dt, before the gradient step
            kernels.lwnn_leak(self.theta_buf, self.nf, xi, self.leak_kind, dt * self.eta * self.leak_sigma)
        ls = self.learning
        if ls is not None:  # (P2)-(P5)
            kernels_composite_learning.lwnn_update_learning(
                self.theta_buf, self.active, self.na, self.wbar, self.phi, xi, dt * self.eta, self.c_theta,
                self.xn, self.centers_buf, ls.zf, ls.Q, ls.N, ls.Qs, ls.Ns, ls.smin, ls.trs, ls.stamp, ls.stored,
                ls.state, ls.qd, ls.qd_prev, ls.a_f, ls.b, ls.b_f, ls.y, ls.alpha, ls.inv_dt, ls.dt_kappa,
                ls.log_g, ls.phi_f, ls.work, ls.tmp)
            return
        pf = self.composite
        if pf is None:
            kernels.lwnn_update(self.theta_buf, self.active, self.na, self.wbar, self.phi, xi,
                                dt * self.eta, self.c_theta)
            return
        kernels.lwnn_update_composite(self.theta_buf, self.active, self.na, self.wbar, self.phi, xi,
                                      dt * self.eta, self.c_theta, self.psi_f, self.last, self.live,
                                      pf.state, pf.qd, pf.qd_prev, pf.a_f, pf.b, pf.b_f, pf.eps, pf.alpha,
                                      pf.inv_dt, pf.dt_gain, pf.horizon)

    def parameters(self) -> np.ndarray:
        """theta of every field (capacity x (2n+1) x n; unallocated fields are 0), for the
        per-period parameter change."""
        return self.theta_buf

    def compiled_view(self, dt: float):
        """The :class:`blf_mujoco.views.NNView` of this network (its arrays, shared, not copied); None
        with composite learning (approximators/composite_learning.py runs in the Python engine only)."""
        if self.learning is not None:
            return None
        comp = composite_view(self.composite, self.n_out, self.psi_f, self.last, self.live)
        return NNView(kind=1, composite=comp, offset=self.offset, scale=self.scale, centers=self.centers_buf, mu2=self.mu2,
                      theta=self.theta_buf, nf=self.nf, mu2_new=self.mu**2, allocate=self.allocate,
                      w_gen=self.w_gen, xn=self.xn, active=self.active, wbar=self.wbar, phi=self.phi,
                      dt_eta=dt * self.eta, c_theta=self.c_theta, leak_kind=self.leak_kind,
                      dt_eta_sigma=dt * self.eta * self.leak_sigma)

    @property
    def n_neurons(self) -> int:
        return int(self.nf[0])

    @property
    def n_active(self) -> int:
        return int(self.na)

    def summary(self) -> dict:
        th = self.theta
        out = {
            "neurons": self.n_neurons,
            "capacity": self.capacity,
            "theta_at_bound_fraction": float(np.mean(np.abs(th) >= self.c_theta)) if th.size else 0.0,
        }
        if self.composite is not None:
            out.update(self.composite.summary())
        return out


def lwnn_bytes(fields: int, n_in: int, n_out: int, composite: bool) -> int:
    """Bytes of the arrays a :class:`LocallyWeightedNN` of ``fields`` fields allocates (centres, radii,
    theta, the work arrays; the filtered regressors with ``composite``), with the two copies of theta
    that the per-period parameter change keeps (blf_mujoco/loop.py)."""
    row = n_in + 1  # one regressor phi_k
    per_field = n_in + 1 + 3 * row * n_out + 2 + row + (row + 2 if composite else 0)
    return resources.WORD * fields * per_field


# ---------------------------------------------------------------------------------- registration


class LWNNParams(StrictModel):
    kind: Literal["lwnn"] = "lwnn"
    layout: Literal["paper13", "grid", "explicit", "online"] = "grid"
    centers: list[list[float]] | None = None  # explicit layout: N x 2n, in (normalised) X units
    grid_points: int = Field(default=3, ge=2)  # grid layout: points per input dimension
    mu: PositiveFloat = 1.5  # radius of every receptive field, X units
    eta: PositiveFloat = 100.0  # learning rate of (29)
    c_theta: PositiveFloat = 0.5  # projection bound of (30)
    normalize: bool = True  # X -> (X - box centre) / box half-width
    capacity: int = Field(default=200, ge=1)  # online layout: most fields allocated
    w_gen: float = Field(default=0.1, gt=0, lt=1)  # online layout: allocate where max w_k <= w_gen
    composite: CompositeParams | None = None  # composite adaptation (Slotine-Li; not in the paper): docs/composite.md
    leakage: LeakageParams | None = None  # sigma- or e-modification of (29) (not in the paper)
    #: Pan-Yu composite learning with interval excitation (not in the paper): approximators/composite_learning.py
    composite_learning: CompositeLearningParams | None = None


_KEY = "controller.approximator"


@register_approximator("lwnn", LWNNParams, "locally weighted NN of sect. 3.2, fixed centres")
def build_lwnn(p: LWNNParams, ctx: ApproximatorContext) -> LocallyWeightedNN:
    d = 2 * ctx.n
    for key, layout in (("grid_points", "grid"), ("capacity", "online"), ("w_gen", "online")):
        if key in p.model_fields_set and p.layout != layout:
            raise ConfigValueError(f"{_KEY}.{key}", f"is used only with layout {layout!r}, not {p.layout!r}")
    if p.layout == "paper13":
        if ctx.n != 1:
            raise ConfigValueError(f"{_KEY}.layout", f"'paper13' is the one-link layout (2 inputs); "
                                                     f"this arm has {d} inputs")
        centers = paper13_centers()
    elif p.layout == "online":
        centers = np.zeros((0, d))
    else:
        centers = fixed_centers(p.layout, p.grid_points, p.centers, d)
    if p.layout != "explicit" and p.centers is not None:
        raise ConfigValueError(f"{_KEY}.centers", f"centers are only used with layout 'explicit', "
                               f"not {p.layout!r}")
    offset, scale = (ctx.x_offset, ctx.x_scale) if p.normalize else (None, None)
    online = p.layout == "online"
    check(p.composite, ctx.dt, _KEY)
    check_learning(p.composite_learning, ctx.dt, _KEY)
    if p.composite is not None and p.composite_learning is not None:
        raise ConfigValueError(f"{_KEY}.composite_learning", "composite adaptation (composite) and composite "
                                                             "learning are two updates: give one")
    fields = p.capacity if online else len(centers)
    key = {"online": "capacity", "grid": "grid_points", "explicit": "centers"}.get(p.layout, "layout")
    cl = learning_bytes(fields, d + 1, ctx.n) if p.composite_learning is not None else 0
    resources.check_bytes(f"{_KEY}.{key}", lwnn_bytes(fields, d, ctx.n, p.composite is not None) + cl,
                          f"{fields} fields on {d} inputs")
    return LocallyWeightedNN(centers, ctx.n, p.mu, p.eta, p.c_theta, offset=offset, scale=scale,
                             capacity=p.capacity if online else None,
                             w_gen=p.w_gen if online else None, n_in=d, composite=p.composite, dt=ctx.dt,
                             leakage=p.leakage, composite_learning=p.composite_learning)
