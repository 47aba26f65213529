"""``blf-mujoco check``: does the theorem's a-priori condition (35) hold for a scenario?

The theorem (sect. 3.3) guarantees abs(q_i - q_c,i) <= b1_i, abs(q'_i) <= b2_i, abs(tau_i) <= tau_d,i when

    b1_i >= k1_i + A_i,    b2_i >= k2_i + A1_i,    tau_d,i >= k3_i + A_r,i                       (35)

    A1_i = max abs(alpha1_i) = max abs(y_d,i' - lambda1_i e1_i)         over Omega_1i  (31), (33)
    A_r,i = max abs(tau_r,i)                                           over Omega_tau,i (32), (34)

(with a position box centred on q_c, A_i bounds abs(y_d,i - q_c,i); 0 in the paper). Two readings
are evaluated, per joint and per constraint:

(a) As written. Omega_1 and Omega_tau are the whole barrier sets abs(e1) <= k1, abs(e2) <= k2. Then
    A1 = Y + lambda1 k1 in closed form, and A_r is infinite: tau_r contains xi = e2/(k2^2 - e2^2),
    unbounded as abs(e2) -> k2 (docs/errata.md#e6). The torque condition is *vacuous*: no finite
    tau_d satisfies it.

(b) Over the sub-level set that V(0) allows. By (39), V' <= -2 lambda V + beta, so for all t
    V(t) <= V_bar = max(V(0), beta / (2 lambda)), with lambda = min(lambda1, lambda2, lambda3),
    beta / (2 lambda) = c/2 + eps^2 / (4 lambda) and c = max sum_k tr(theta~_k^T theta~_k) / eta over
    the projection box. Each BLF term is at most V, so 1/2 log(k^2 / (k^2 - e^2)) <= V_bar, i.e.

        abs(e_j,i) <= rho k_j,i,     rho = sqrt(1 - exp(-2 V_bar))        (j = 1, 2, 3)

    V(0) = V3(0) + (NN term at t = 0), the NN term bounded over theta* in the projection box with
    theta(0) = 0. eps, the bound on the local approximation errors (26), is not known a priori, but
    it is bounded from below: the f_hat the projection box allows cannot exceed F_i, so eps >=
    sup_D (abs(f_i) - F_i) with f from the controller's nominal model (:func:`bounds.eps_lower_bound`;
    sup ||f|| when f_hat = 0). The conditions use the larger of that bound and the declared
    ``--epsilon`` (default 0); both are reported. With those sets A1 = Y + lambda1
    rho k1 and A_r is the max of abs(tau_r) over abs(e1) <= rho k1, abs(e2) <= rho k2, abs(y_d - q_c) <= A,
    abs(y_d') <= Y, abs(y_d'') <= Y2 (tau_r needs y_d'' too), with the nominal M(q) at q = y_d + e1
    and the worst f_hat that the projection allows at X = (q, q'). That max is estimated from below
    by sampling (random points, the vertices, coordinate refinement) and bounded from above by the
    triangle inequality term by term; the verdict is "holds" when even the upper bound satisfies
    (35), "fails" when the sampled value already violates it, "undecided" in between.

Verdicts: holds, fails, undecided, vacuous (the condition cannot hold for any finite bound).
The theorem is a continuous-time result. The sampled-data condition (docs/errata.md#o1) is part of
the verdict: the local gains of the e2-e3 loop (omega^2 = lambda_max(diag(k3^2 - e3^2) M^-1
diag(xi'(e2)) M^-1), xi' = (k2^2 + e2^2)/(k2^2 - e2^2)^2), of the e1-e2 loop and of e2 itself, each at
its worst point of the sub-level set (abs(e2) = rho k2, abs(e1) = rho k1, e3 = 0), times the control
period, must stay below :data:`OMEGA_DT_WARN`. omega dt at e = 0 (along y_d and over the position
box) is reported beside it. The hints (:mod:`.hints`) say which condition is tight and what to change.

Modules: :mod:`.bounds` (the maxima and bounds), :mod:`.conditions` (``check``), :mod:`.report`
(what is reported), :mod:`.hints`.
"""


from blf_mujoco.feasibility.bounds import MAX_SAMPLES, OMEGA_DT_WARN, SAMPLE_WORDS_PER_JOINT, check_samples
from blf_mujoco.feasibility.conditions import check
from blf_mujoco.feasibility.report import Condition, Reading, Report

__all__ = ["MAX_SAMPLES", "OMEGA_DT_WARN", "SAMPLE_WORDS_PER_JOINT", "Condition", "Reading", "Report", "check",
           "check_samples"]
