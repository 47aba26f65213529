"""What ``blf-mujoco check`` reports (docs/feasibility.md): the conditions of (35) per joint and
constraint in both readings, the sampled-data condition over the sub-level set, the hints, and their
text and JSON forms."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

_CONSTRAINTS = ("q", "qd", "tau")
_LABEL = {"q": "q", "qd": "q'", "tau": "tau", "dt": "omega dt"}
_ORDER = {"vacuous": 3, "fails": 2, "undecided": 1, "holds": 0}


@dataclass
class Condition:
    joint: str
    constraint: str  # "q", "qd", "tau" ("dt": the sampled-data condition)
    condition: str  # the inequality, in words
    required: float  # right-hand side: k + A (sampled estimate for tau in reading b)
    required_upper: float  # an upper bound of the right-hand side (= required where exact)
    bound: float  # b1, b2, tau_d
    margin: float  # bound - required
    verdict: str  # holds / fails / undecided / vacuous
    note: str = ""


@dataclass
class Reading:
    name: str
    e_bounds: dict[str, list[float]]  # e1, e2, e3: the sets the maxima are taken over
    A1: list[float]
    Ar: list[float]  # sampled estimate (from below); inf in reading (a)
    Ar_upper: list[float]
    conditions: list[Condition]

    def verdicts(self) -> dict[str, str]:
        """Worst verdict per constraint over the joints, with the joints where it is not 'holds'."""
        out = {}
        for c in _CONSTRAINTS:
            conds = [x for x in self.conditions if x.constraint == c]
            worst = max(conds, key=lambda x: _ORDER[x.verdict]).verdict
            bad = [x.joint for x in conds if x.verdict != "holds"]
            out[c] = worst + (f" ({', '.join(bad)})" if bad and len(conds) > 1 else "")
        return out

    def holds(self) -> bool:
        return all(c.verdict == "holds" for c in self.conditions)


@dataclass
class Report:
    source: str
    applicable: bool
    reason: str = ""
    joint_names: list[str] = field(default_factory=list)
    approximator: str = ""
    A: list[float] = field(default_factory=list)
    Y: list[float] = field(default_factory=list)
    Y2: list[float] = field(default_factory=list)
    e0: dict[str, list[float]] = field(default_factory=dict)
    V3_0: float = 0.0
    V3_0_terms: dict[str, float] = field(default_factory=dict)
    nn_term_0: float = 0.0  # upper bound of the NN term of V at t = 0
    c_half: float = 0.0  # c / 2 of the proof
    epsilon: float = 0.0  # the eps used: max(declared, lower bound)
    epsilon_declared: float = 0.0  # --epsilon (0 when not given)
    epsilon_lower: float = 0.0  # lower bound of eps over D (bounds.eps_lower_bound)
    epsilon_joint: list[float] = field(default_factory=list)  # per joint: sup (abs(f_i) - F_i) over D
    sup_f: list[float] = field(default_factory=list)  # rad/s^2, sup over D of abs(f_i), nominal model
    sup_f_hat: list[float] = field(default_factory=list)  # rad/s^2, the most abs(f_hat_i) the projection allows
    epsilon_note: str = ""
    lam: float = 0.0
    V_bar: float = 0.0
    rho: float = 1.0
    nn_note: str = ""
    literal: Reading | None = None
    sublevel: Reading | None = None
    omega: float = 0.0  # rad/s, max along the reference q = y_d(t), at e = 0
    omega_dt: float = 0.0
    omega_box: float = 0.0  # rad/s, max over the whole position box, at e = 0
    omega_box_dt: float = 0.0
    #: the sampled-data gains over the sub-level set (abs(e_j) <= rho k_j), each at its worst point
    omega_sub: float = 0.0  # rad/s, e2-e3 loop: abs(e2) = rho k2, e3 = 0, q at omega_sub_q
    omega_sub_q: list[float] = field(default_factory=list)
    omega_sub_e2: list[float] = field(default_factory=list)
    omega12_sub: float = 0.0  # rad/s, e1-e2 loop: abs(e1) = rho k1, e2 = 0, at joint omega12_joint
    omega12_joint: str = ""
    e2_rate_sub: float = 0.0  # 1/s, lambda2 + xi'(rho k2)/2, at joint e2_rate_joint
    e2_rate_joint: str = ""
    xi_gain_ratio: float = 1.0  # xi'(rho k2) / xi'(0) at the worst joint
    sampled: list[Condition] = field(default_factory=list)  # each gain x dt against its limit
    tau_ref: list[float] = field(default_factory=list)  # N m, max abs of the torque y_d needs (nominal model)
    tau_ref_t: list[float] = field(default_factory=list)  # s, when
    samples: int = 0
    suggestions: list[str] = field(default_factory=list)
    hints: list[str] = field(default_factory=list)  # which condition is tight and what to change
    assumptions: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {**asdict(self), "verdict": self.verdict() if self.applicable else "not applicable"}

    def holds(self) -> bool:
        """The a-priori guarantee, sampled data included: (35) over the sub-level set and omega dt there."""
        return self.applicable and self.sublevel.holds() and all(c.verdict == "holds" for c in self.sampled)

    def verdict(self) -> str:
        """holds / undecided / fails / vacuous: the worst over reading (b) and the sampled-data condition."""
        return max([c.verdict for c in self.sublevel.conditions + self.sampled], key=_ORDER.get)

    def sampled_verdict(self) -> str:
        """The worst verdict of the sampled-data conditions."""
        return max([c.verdict for c in self.sampled], key=_ORDER.get)

    # ------------------------------------------------------------------------------ text
    def one_line(self) -> str:
        if not self.applicable:
            return f"feasibility (35): not applicable ({self.reason})"
        a, b = self.literal.verdicts(), self.sublevel.verdicts()
        fa = ", ".join(f"{_LABEL[c]} {a[c]}" for c in _CONSTRAINTS)
        fb = ", ".join(f"{_LABEL[c]} {b[c]}" for c in _CONSTRAINTS)
        tail = "a-priori guarantee holds over V(0)'s sub-level set" if self.holds() else "no a-priori guarantee"
        return (f"feasibility (35): as written: {fa}; over V(0)'s sub-level set (eps = {self.epsilon:.3g}): "
                f"{fb}, sampled data {self.sampled_verdict()} -> {tail}"
                f"{'; ' + self.hints[0] if self.hints else ''} (details: blf-mujoco check)")

    def text(self) -> str:
        if not self.applicable:
            return f"{self.source}: condition (35) of the theorem is not applicable: {self.reason}."
        f = _fmt
        L = [f"Condition (35) of the theorem for {self.source}",
             f"(controller blf, approximator {self.approximator}; sampled with {self.samples} points)", "",
             f"Reference bounds (Assumption 3): A = {f(self.A)} rad (about q_center), Y = {f(self.Y)} rad/s, "
             f"abs(y_d'') <= {f(self.Y2)} rad/s^2",
             f"Initial errors: e1(0) = {f(self.e0['e1'])}, e2(0) = {f(self.e0['e2'])}, e3(0) = {f(self.e0['e3'])}",
             ""]
        L += ["(a) As written: Omega_1 (33) and Omega_tau (34) are the whole barrier sets "
              "abs(e1) <= k1, abs(e2) <= k2."]
        L += _table(self.literal)
        L += ["", "(b) Over the sub-level set that V(0) allows (V(t) <= V_bar = max(V(0), c/2 + eps^2/(4 lambda)), from (39)):",
              f"    V3(0) = {self.V3_0:.4g} (e1: {self.V3_0_terms['e1']:.4g}, e2: {self.V3_0_terms['e2']:.4g}, "
              f"e3: {self.V3_0_terms['e3']:.4g}); NN term at t = 0 <= {self.nn_term_0:.4g}; c/2 = {self.c_half:.4g}"
              + (f" ({self.nn_note})" if self.nn_note else ""),
              f"    eps >= {self.epsilon_lower:.4g} over D: sup abs(f) = {f(self.sup_f)} rad/s^2 (nominal model) "
              f"against abs(f_hat) <= {f(self.sup_f_hat)} (the projection box), per joint {f(self.epsilon_joint)}; "
              f"declared {self.epsilon_declared:.4g}",
              f"    eps = {self.epsilon:.4g} ({self.epsilon_note}); lambda = {self.lam:.4g}; "
              f"V_bar = {self.V_bar:.4g}; rho = sqrt(1 - exp(-2 V_bar)) = {self.rho:.6g}",
              f"    so abs(e1) <= {f(self.sublevel.e_bounds['e1'])}, abs(e2) <= {f(self.sublevel.e_bounds['e2'])}, "
              f"abs(e3) <= {f(self.sublevel.e_bounds['e3'])}"]
        L += _table(self.sublevel)
        L += ["", "Sampled data (the theorem is continuous-time; docs/errata.md#o1): the local gains at their worst "
              "over the sub-level set, times the control period",
              f"    e2-e3 loop: omega = {self.omega_sub:.4g} rad/s at abs(e2) = rho k2 = {f(self.omega_sub_e2)}, e3 = 0, "
              f"q = {f(self.omega_sub_q)} (xi' there is {self.xi_gain_ratio:.3g} x its value at e2 = 0)",
              f"    e1-e2 loop: {self.omega12_sub:.4g} rad/s at abs(e1) = rho k1, e2 = 0 ({self.omega12_joint}); "
              f"e2 rate lambda2 + xi'/2 = {self.e2_rate_sub:.4g} 1/s ({self.e2_rate_joint})",
              f"    for comparison, at e = 0: omega dt = {self.omega_dt:.3g} along y_d(t), {self.omega_box_dt:.3g} at "
              f"worst in the position box (omega = {self.omega:.4g} / {self.omega_box:.4g} rad/s)"]
        L += _table(Reading("sampled data", {}, [], [], [], self.sampled))
        if self.holds():
            verdict = ("the a-priori guarantee holds over V(0)'s sub-level set, sampled data included, under the "
                       "assumptions below" + ("" if self.literal.holds() else "; (35) as written does not hold"))
        else:
            verdict = ("the theorem's a-priori guarantee does not apply to this scenario (reading (b) of (35) or its "
                       "sampled-data condition does not hold for every joint and constraint); the constraints may "
                       "still hold in simulation")
        L += ["", f"Verdict: {self.verdict()}: {verdict}."]
        if self.hints:
            L += ["", "Hints (what is tight, and what to change):"] + [f"  - {h}" for h in self.hints]
        if self.suggestions:
            L += ["", "Suggestions (each alone, other values unchanged; changing k1, k2 or lambda1 also changes "
                      "V(0): run the check again):"]
            L += [f"  - {s}" for s in self.suggestions]
        L += ["", "Assumptions:"] + [f"  - {a}" for a in self.assumptions]
        return "\n".join(L)


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def _table(r: Reading) -> list[str]:
    rows = [("joint", "constraint", "condition", "required", "bound", "margin", "verdict")]
    for c in r.conditions:
        req = f"{c.required:.4g}" if c.required_upper == c.required else f"{c.required:.4g}..{c.required_upper:.4g}"
        rows.append((c.joint, _LABEL[c.constraint], c.condition, req, f"{c.bound:.4g}", f"{c.margin:.4g}",
                     c.verdict + (f" ({c.note})" if c.note else "")))
    w = [max(len(r_[i]) for r_ in rows) for i in range(6)]
    return ["    " + "  ".join(x.ljust(w[i]) for i, x in enumerate(r_[:6])) + "  " + r_[6] for r_ in rows]
