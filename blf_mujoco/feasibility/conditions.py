"""``check`` itself: condition (35) in both readings, the sampled-data condition over the sub-level
set, and the suggestions (docs/feasibility.md; the package docstring has the maths)."""

from __future__ import annotations

import itertools
import math

import numpy as np

from blf_mujoco import runner, scenario
from blf_mujoco.approximators import get_approximator
from blf_mujoco.feasibility import hints
from blf_mujoco.feasibility.bounds import (
    E2_RATE_DT_MAX,
    OMEGA_DT_WARN,
    Evaluator,
    check_samples,
    e2_rate,
    eps_lower_bound,
    max_tau_r,
    nn_terms,
    omega_12,
    omega_max,
    reference_bounds,
    reference_path,
    reference_torque,
    upper_tau_r,
    xi_gain,
)
from blf_mujoco.feasibility.report import Condition, Reading, Report
from blf_mujoco.schema import validate_table


def _condition(joint, c, cond, required, bound, required_upper=None, note="") -> Condition:
    up = required if required_upper is None else required_upper
    if not math.isfinite(required):
        return Condition(joint, c, cond, math.inf, math.inf, bound, -math.inf, "vacuous", note)
    if up <= bound:
        verdict = "holds"
    elif required > bound:
        verdict = "fails"
    else:
        verdict = "undecided"
    return Condition(joint, c, cond, required, up, bound, bound - required, verdict, note)


def initial_errors(setup, g, e3_init: str):
    """(e1(0), e2(0), e3(0)) of a built scenario and the BLF terms of V3(0) ((4), (9), (16), log form:
    errata E1), 1/2 sum log(k^2/(k^2 - e^2)) for each."""
    sig = setup.controller.signals
    e1_0, e2_0 = sig["e1"].copy(), sig["e2"].copy()
    e3_0 = -sig["tau_r"].copy() if e3_init == "tau_zero" else np.zeros_like(e1_0)
    terms = {name: float(0.5 * np.sum(np.log(k**2 / (k**2 - e**2))))
             for name, e, k in (("e1", e1_0, g["k1"]), ("e2", e2_0, g["k2"]), ("e3", e3_0, g["k3"]))}
    return (e1_0, e2_0, e3_0), terms


def initial_V3(scn: scenario.Scenario) -> float:
    """V3(0) of a scenario's initial state (its draw, for a random one), without the rest of the check."""
    res = scenario.resolve(scn)
    ctrl = res.controller
    g = {k: np.asarray(getattr(ctrl, k), dtype=float) for k in ("k1", "k2", "k3")}
    return sum(initial_errors(runner.build(res), g, ctrl.e3_init)[1].values())


def check(scn: scenario.Scenario, epsilon: float | None = None, samples: int = 4000, seed: int = 0) -> Report:
    """Evaluate (35) for a scenario. ``epsilon``: the declared bound of (26) (None: 0); the conditions
    use the larger of it and the lower bound over D (:func:`~blf_mujoco.feasibility.bounds.eps_lower_bound`)."""
    res = scenario.resolve(scn)
    check_samples(samples, res.n, scn.source)
    setup = runner.build(res)  # validates the initial errors against the barriers
    ctrl = res.controller
    if ctrl.kind != "blf":
        return Report(scn.source, False, f"controller {ctrl.kind!r} is not the BLF law of (6)-(19)")
    n = res.n
    rng = np.random.default_rng(seed)
    g = {k: np.asarray(getattr(ctrl, k), dtype=float) for k in ("lambda1", "k1", "k2", "k3")}
    g["lambda2"], g["lambda3"] = float(ctrl.lambda2), float(ctrl.lambda3)
    raw = ctrl.model_dump(mode="python")["approximator"]
    approx_table = validate_table(get_approximator(raw["kind"]).params, raw,  # defaults filled in
                                  "controller.approximator").model_dump(mode="python")
    A, Y, Y2, ref_how = reference_bounds(res, setup)
    (e1_0, e2_0, e3_0), terms = initial_errors(setup, g, ctrl.e3_init)
    k1, k2, k3 = g["k1"], g["k2"], g["k3"]
    V3_0 = sum(terms.values())
    fbound, nn0, c_half, nn_note = nn_terms(setup, approx_table, n)
    lam = float(min(g["lambda1"].min(), g["lambda2"], g["lambda3"]))
    D_lo = np.concatenate([res.q_center - res.b1, -res.b2])
    D_hi = np.concatenate([res.q_center + res.b1, res.b2])
    eps_b = eps_lower_bound(setup, fbound, D_lo, D_hi, rng, min(samples, 2000))
    declared = 0.0 if epsilon is None else float(epsilon)
    epsilon = max(declared, eps_b["lower"])
    if fbound is None:
        eps_note = "f_hat has no a-priori bound, so no lower bound; " + ("given" if declared else "0 assumed")
    elif epsilon > declared:
        eps_note = ("the lower bound over D: the projection box cannot represent f there"
                    + (f" (declared {declared:.4g})" if declared else ""))
    else:
        eps_note = "declared (--epsilon)" if declared else "0: the projection box can represent f over D"
    V_bar = max(V3_0 + nn0, c_half + epsilon**2 / (4 * lam))
    rho = math.sqrt(-math.expm1(-2 * V_bar)) if math.isfinite(V_bar) else 1.0
    names = res.joint_names
    b1, b2, tau_d = res.b1, res.b2, res.tau_d

    # (a) as written
    A1a = Y + g["lambda1"] * k1
    conds = []
    for i, j in enumerate(names):
        conds.append(_condition(j, "q", "b1 >= k1 + A", float(k1[i] + A[i]), float(b1[i])))
        conds.append(_condition(j, "qd", "b2 >= k2 + A1", float(k2[i] + A1a[i]), float(b2[i])))
        conds.append(_condition(j, "tau", "tau_d >= k3 + A_r", math.inf, float(tau_d[i]),
                                note="A_r = inf: xi = e2/(k2^2 - e2^2) is unbounded on abs(e2) <= k2, docs/errata.md#e6"))
    literal = Reading("as written (33)-(34)", {"e1": list(k1), "e2": list(k2), "e3": list(k3)},
                      list(A1a), [math.inf] * n, [math.inf] * n, conds)

    # (b) over the sub-level set
    e1m, e2m, e3m = rho * k1, rho * k2, rho * k3
    A1b = Y + g["lambda1"] * e1m
    exhausted = rho >= 1.0 - 1e-15 or fbound is None
    if exhausted:
        Ar = np.full(n, math.inf)
        Ar_up = np.full(n, math.inf)
        ar_note = ("V_bar is infinite or so large that the sub-level set is the whole barrier set"
                   if rho >= 1.0 - 1e-15 else "f_hat has no a-priori bound")
    else:
        ev = Evaluator(setup, g, fbound)
        ranges = [(-e1m, e1m), (-e2m, e2m), (res.q_center - A, res.q_center + A), (-Y, Y), (-Y2, Y2)]
        Ar, _ = max_tau_r(ev, ranges, rng, samples)
        Xs = rng.uniform(D_lo, D_hi, size=(samples, 2 * n))
        Fmax = fbound(Xs).max(axis=0)
        Ar_up = np.maximum(upper_tau_r(setup, g, e1m, e2m, A, Y2, Fmax, rng, min(samples, 2000)), Ar)
        ar_note = ""
    conds = []
    for i, j in enumerate(names):
        conds.append(_condition(j, "q", "b1 >= rho k1 + A", float(e1m[i] + A[i]), float(b1[i])))
        conds.append(_condition(j, "qd", "b2 >= rho k2 + A1", float(e2m[i] + A1b[i]), float(b2[i])))
        conds.append(_condition(j, "tau", "tau_d >= rho k3 + A_r", float(e3m[i] + Ar[i]), float(tau_d[i]),
                                required_upper=float(e3m[i] + Ar_up[i]), note=ar_note))
    sublevel = Reading("over V(0)'s sub-level set", {"e1": list(e1m), "e2": list(e2m), "e3": list(e3m)},
                       list(A1b), list(Ar), list(Ar_up), conds)

    lo, hi = res.q_center - res.b1, res.q_center + res.b1
    Q = rng.uniform(lo, hi, size=(min(samples, 2000), n))
    if n <= 10:
        Q = np.concatenate([Q, np.array(list(itertools.product(*zip(lo, hi)))), [res.q_center]])
    zero = np.zeros(n)
    omega_box, _ = omega_max(setup, g, Q, zero)
    path = reference_path(setup)
    omega, _ = omega_max(setup, g, path[1], zero)
    # Sampled data over the sub-level set: every gain grows with abs(e2) (xi', monotone) and shrinks with
    # abs(e3) (k3^2 - e3^2), so the worst is abs(e2) = rho k2, e3 = 0; q where y_d + e1 can be.
    qlo, qhi = np.maximum(res.q_center - A - e1m, lo), np.minimum(res.q_center + A + e1m, hi)
    Qs = rng.uniform(qlo, qhi, size=(min(samples, 2000), n))
    if n <= 10:
        Qs = np.concatenate([Qs, np.array(list(itertools.product(*zip(qlo, qhi)))), [(qlo + qhi) / 2]])
    omega_s, q_s = omega_max(setup, g, Qs, e2m) if rho < 1.0 else (math.inf, res.q_center)
    with np.errstate(divide="ignore", invalid="ignore"):  # rho = 1: the gains are infinite
        w12 = omega_12(k1, k2, e1m, zero)
        r2 = e2_rate(g["lambda2"], k2, e2m)
        ratio = xi_gain(e2m, k2) * k2**2
    dt = res.control_dt
    unbounded = "the sub-level set is the whole barrier set: xi' is unbounded"
    sampled = [
        _condition(names[0] if n == 1 else "all", "dt", f"omega_23 dt <= {OMEGA_DT_WARN} (e2-e3 loop)", omega_s * dt,
                   OMEGA_DT_WARN, note="" if math.isfinite(omega_s) else unbounded),
        _condition(names[int(w12.argmax())], "dt", f"omega_12 dt <= {OMEGA_DT_WARN} (e1-e2 loop)",
                   float(w12.max()) * dt, OMEGA_DT_WARN),
        _condition(names[int(r2.argmax())], "dt", f"(lambda2 + xi'/2) dt <= {E2_RATE_DT_MAX} (e2 loop)",
                   float(r2.max()) * dt, E2_RATE_DT_MAX, note="" if math.isfinite(r2.max()) else unbounded),
    ]
    tau_ref, tau_ref_t = reference_torque(setup, path)
    report = Report(
        source=scn.source, applicable=True, joint_names=names, approximator=approx_table.get("kind", ""),
        A=list(A), Y=list(Y), Y2=list(Y2), e0={"e1": list(e1_0), "e2": list(e2_0), "e3": list(e3_0)},
        V3_0=V3_0, V3_0_terms=terms, nn_term_0=nn0, c_half=c_half, epsilon=float(epsilon),
        epsilon_declared=declared, epsilon_lower=float(eps_b["lower"]), epsilon_joint=eps_b["per_joint"],
        sup_f=eps_b["sup_f"], sup_f_hat=eps_b["sup_f_hat"], epsilon_note=eps_note,
        lam=lam, V_bar=V_bar, rho=rho, nn_note=nn_note, literal=literal,
        sublevel=sublevel, omega=omega, omega_dt=omega * res.control_dt, omega_box=omega_box,
        omega_box_dt=omega_box * res.control_dt, omega_sub=omega_s, omega_sub_q=list(q_s), omega_sub_e2=list(e2m),
        omega12_sub=float(w12.max()), omega12_joint=names[int(w12.argmax())], e2_rate_sub=float(r2.max()),
        e2_rate_joint=names[int(r2.argmax())], xi_gain_ratio=float(ratio.max()), sampled=sampled,
        tau_ref=list(tau_ref), tau_ref_t=list(tau_ref_t), samples=samples)
    report.suggestions = _suggestions(report, res, g, A, Y, e1_0, e2_0, ctrl.e3_init)
    report.hints = hints.hints(report, res, g, approx_table)
    report.assumptions = [
        f"reference bounds A, Y and abs(y_d'') <= Y2: {ref_how}; (34) bounds y_d, y_d' only, tau_r also needs y_d''",
        "Omega_tau is a product of boxes per joint (as (34)); the real reference is one curve inside it",
        "M(q) is the controller's nominal model ([nominal]), f_hat the worst value its projection allows",
        "reading (b) takes the theorem's (39) as given: theta* in the projection box, abs(local error) <= eps on D",
        f"V(0) includes the NN term with the worst theta* in the box ({nn_note})",
        "A_r in (b): sampled max (a lower estimate) .. triangle-inequality bound (an upper one, with max abs(M_ij) "
        "sampled over q); 'holds' needs the upper one",
        "eps: a lower bound over D (sampled points of D, so itself from below); the true eps may be larger",
        "sampled data: the gains are those of the loops linearised at the worst point of the sub-level set; "
        f"{OMEGA_DT_WARN} is a measured threshold (docs/errata.md#o1), not a theorem",
    ]
    return report


def _suggestions(r: Report, res, g, A, Y, e1_0, e2_0, e3_init) -> list[str]:
    out = []
    k1, k2, l1 = g["k1"], g["k2"], g["lambda1"]
    b1, b2, tau_d = res.b1, res.b2, res.tau_d
    for i, j in enumerate(res.joint_names):
        ca = {c.constraint: c for c in r.literal.conditions if c.joint == j}
        cb = {c.constraint: c for c in r.sublevel.conditions if c.joint == j}
        if ca["q"].verdict != "holds":
            room = b1[i] - A[i]
            if room > abs(e1_0[i]):
                out.append(f"{j}: k1 <= b1 - A = {room:.4g} (> abs(e1(0)) = {abs(e1_0[i]):.4g}) makes b1 >= k1 + A hold")
            out.append(f"{j}: b1 >= k1 + A = {k1[i] + A[i]:.4g} makes b1 >= k1 + A hold")
        if ca["qd"].verdict != "holds":
            room = b2[i] - Y[i] - l1[i] * k1[i]
            if room > abs(e2_0[i]):
                out.append(f"{j}: k2 <= b2 - A1 = {room:.4g} (> abs(e2(0)) = {abs(e2_0[i]):.4g})")
            else:
                out.append(f"{j}: no k2 > abs(e2(0)) = {abs(e2_0[i]):.4g} fits: b2 - A1 = {room:.4g} "
                           f"(A1 = Y + lambda1 k1 = {Y[i] + l1[i] * k1[i]:.4g})")
            room_l = b2[i] - k2[i] - Y[i]
            if room_l > 0:
                lmax = room_l / k1[i]
                e1i = e1_0[i]
                e2_new = e2_0[i] - l1[i] * e1i + lmax * e1i  # e2(0) = q'(0) - y_d'(0) + lambda1 e1(0)
                ok = abs(e2_new) < k2[i]
                out.append(f"{j}: lambda1 <= (b2 - k2 - Y)/k1 = {lmax:.4g}"
                           + ("" if ok else f" (but then abs(e2(0)) = {abs(e2_new):.4g} >= k2)"))
                kmax = room_l / l1[i]
                if kmax > abs(e1_0[i]):
                    out.append(f"{j}: k1 <= (b2 - k2 - Y)/lambda1 = {kmax:.4g} (> abs(e1(0)) = {abs(e1_0[i]):.4g})")
            out.append(f"{j}: b2 >= k2 + A1 = {k2[i] + Y[i] + l1[i] * k1[i]:.4g}")
        if ca["tau"].verdict == "vacuous":
            out.append(f"{j}: no finite tau_d satisfies (35) as written (A_r = inf); see reading (b)")
        c = cb["q"]
        if c.verdict != "holds" and ca["q"].verdict == "holds":
            out.append(f"{j}: (b) needs b1 >= {c.required:.4g}")
        c = cb["qd"]
        if c.verdict != "holds":
            out.append(f"{j}: (b) needs b2 >= rho k2 + A1 = {c.required:.4g}")
        c = cb["tau"]
        if c.verdict in ("fails", "undecided"):
            Ar = r.sublevel.Ar[i]
            out.append(f"{j}: (b) needs tau_d >= rho k3 + A_r = {c.required:.4g} (sampled; "
                       f"{c.required_upper:.4g} to be certain)")
            if tau_d[i] > Ar and r.rho > 0:
                note = "" if e3_init == "zero" else " (e3_init = 'tau_zero': V(0) depends on k3 too)"
                out.append(f"{j}: (b) k3 <= (tau_d - A_r)/rho = {(tau_d[i] - Ar) / r.rho:.4g}{note}")
            else:
                out.append(f"{j}: (b) A_r = {Ar:.4g} >= tau_d alone: lower lambda2, widen k2 (smaller xi) or start closer "
                           "to the reference (smaller V(0))")
        if c.verdict == "vacuous":
            out.append(f"{j}: (b) is vacuous too: {c.note}")
    return out
