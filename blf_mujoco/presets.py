"""Compare presets: a controller table built from a scenario, by name, and the one rule that turns a
name of ``compare --controllers`` or of a benchmark suite into a controller table
(:func:`controller_table`).

A name is, in this order:

1. a **preset** (registered here, or by a user's package with :func:`register_preset`): a table
   built from the scenario itself (its BLF gains, its nominal model's inertia), merged with a
   ``[compare.<name>]`` table of the scenario key by key (a table with another ``kind`` replaces it);
2. a **table**: ``[compare.<name>]`` of the scenario (or ``[benchmark.compare.<name>]`` of a suite),
   a whole controller table with its ``kind``;
3. a **registered controller kind** (built in, ``--plugin``, an entry point): its parameter
   model's defaults (one line naming the parameters it needs if it has no defaults for them).

Presets (documented in docs/compare.md):

    scenario     the scenario's own [controller], unchanged
    blf_lwnn     the scenario's BLF gains with its LWNN (or the LWNN defaults if it has none)
    blf_composite  blf_lwnn with Slotine-Li composite adaptation (docs/composite.md)
    blf_none     the same gains with f_hat = 0: the ablation that shows what the NN adds
    blf_sigma    blf_lwnn with sigma-modification of (29) (approximators/leakage.py)
    blf_emod     blf_lwnn with e-modification of (29)
    blf_composite_learning  blf_lwnn with Pan-Yu composite learning, interval excitation (approximators/composite_learning.py)
    blf_rbf      the same gains with a Gaussian RBF network (He, Chen & Yin 2016): on the LWNN's grid,
                 or allocated online (width mu/2) where the LWNN is, with its learning rate and
                 projection bound where the scenario has them
    blf_quadratic, blf_no_e1_barrier, blf_no_e2_barrier, blf_no_torque_barrier
                 blf_lwnn with every, the e1, the e2 or the e3 barrier replaced by the quadratic
                 e^2 / (2 k^2) (the barrier ablations, docs/compare.md#barrier-ablations)
    pd           PD, kp = M_ii(q0) w^2, kd = 2 zeta M_ii(q0) w (nominal M; w = 5 rad/s, zeta = 1)
    pd_gravity   the same PD plus the nominal model's gravity G(q)
    ctc          computed torque with the nominal model, kp = w^2, kd = 2 zeta w
    ctc_oracle   the same with the plant's exact model: an ORACLE, an upper bound only
    cbf_qp       the ctc preset's gains filtered by a CBF QP (docs/cbf_qp.md)
    ctc_pid      computed torque with integral action: triple pole at w (kp = 3 w^2, kd = 3 w,
                 ki = w^3), saturated to tau_d, conditional-integration anti-windup (docs/rivals.md)
    mpc          linear MPC on the feedback-linearised arm, weights equivalent to kp = w^2, kd = 2 zeta w
    cbf_robust   cbf_qp with a worst-case margin for a declared 25 % error of M_n^-1
    cbf_lwnn     cbf_qp whose drift adds an online LWNN's learned correction
    ppc          prescribed-performance control, funnels from the scenario's BLF barriers
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.registry import Registry

#: Bandwidth and damping of the PD and computed-torque presets.
PRESET_OMEGA = 5.0  # rad/s
PRESET_ZETA = 1.0
#: Composite adaptation of the blf_composite preset (docs/composite.md): gain (1/s) and filter
#: bandwidth (rad/s), each capped for the control period (gain dt <= 0.5, bandwidth dt <= 0.1).
COMPOSITE_GAIN = 100.0
COMPOSITE_BANDWIDTH = 50.0


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    #: ``build(scn, res) -> controller table`` (a dict with ``kind``)
    build: Callable


#: The compare presets (blf_mujoco.registry.Registry; entry-point group ``blf_mujoco.presets``).
PRESETS: Registry[Preset] = Registry("presets", "controller preset", key_field="name", group="blf_mujoco.presets")


def register_preset(name: str, description: str):
    """Decorator: register ``build(scn, res) -> controller table`` as the preset ``name``."""

    def deco(build):
        PRESETS.add(Preset(name, description, build))
        return build

    return deco


def preset_names() -> list[str]:
    """The presets in the order they were registered (the order of compare's tables)."""
    return PRESETS.keys_in_order()


def get_preset(name: str) -> Preset:
    return PRESETS.get(name)


def merge(base: dict, over: dict) -> dict:
    """Deep merge: tables key by key, anything else replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _nominal_diag(res) -> list[float]:
    """Diagonal of the nominal M(q0) (kg m^2), for the PD presets' gains."""
    from blf_mujoco import arms
    from blf_mujoco.plant import NominalModel

    nom = NominalModel(arms.compile_nominal(res.build_spec(), res.cfg.nominal.mass_scale))
    return [float(v) for v in np.diag(nom.update(res.q0))]


# ------------------------------------------------------------------------------ built-in presets
@register_preset("scenario", "the scenario's own [controller], unchanged")
def _scenario(scn, res) -> dict:
    return scn.controller.model_dump(mode="python")


def _pd(kind: str):
    def build(scn, res) -> dict:
        w, z = PRESET_OMEGA, PRESET_ZETA
        m = _nominal_diag(res)
        return {"kind": kind, "kp": [mi * w * w for mi in m], "kd": [2 * z * mi * w for mi in m]}

    return build


register_preset("pd", f"PD, kp = M_ii(q0) w^2, kd = 2 zeta M_ii(q0) w, w = {PRESET_OMEGA:g} rad/s, "
                      f"zeta = {PRESET_ZETA:g}")(_pd("pd"))
register_preset("pd_gravity", "the PD preset plus gravity compensation from the nominal model")(_pd("pd_gravity"))


def _ctc(kind: str):
    def build(scn, res) -> dict:
        return {"kind": kind, "kp": PRESET_OMEGA ** 2, "kd": 2 * PRESET_ZETA * PRESET_OMEGA}

    return build


register_preset("ctc", f"computed torque, nominal model, kp = w^2, kd = 2 zeta w (w = {PRESET_OMEGA:g} rad/s)")(
    _ctc("ctc"))
register_preset("ctc_oracle", "computed torque with the plant's exact model: ORACLE, an upper bound only")(
    _ctc("ctc_oracle"))
register_preset("cbf_qp", "the ctc preset's gains filtered by a CBF QP (position, velocity and torque box; "
                          "docs/cbf_qp.md)")(_ctc("cbf_qp"))


#: The model-error bound the cbf_robust preset declares (relative error of M_n^-1).
ROBUST_MASS_ERROR = 0.25
#: The ppc preset's funnels: from the BLF's k1, k2 at t = 0 to these fractions of them, at this rate.
PPC_RHO_INF = (0.25, 0.5)
PPC_RATE = 1.0  # 1/s


@register_preset("ctc_pid", f"computed torque with integral action, triple pole at w = {PRESET_OMEGA:g} rad/s "
                            "(kp = 3 w^2, kd = 3 w, ki = w^3), saturated to tau_d, conditional-integration "
                            "anti-windup (docs/rivals.md)")
def _ctc_pid(scn, res) -> dict:
    w = PRESET_OMEGA
    return {"kind": "ctc_pid", "kp": 3 * w * w, "kd": 3 * w, "ki": w ** 3}


@register_preset("mpc", "linear MPC on the nominal model's feedback-linearised arm (5 stages of 80 ms), "
                        "soft q/q' box, tau_d through M_n(q) (docs/rivals.md)")
def _mpc(scn, res) -> dict:
    return {"kind": "mpc"}


@register_preset("cbf_robust", f"the cbf_qp preset with a worst-case margin for a declared "
                               f"{100 * ROBUST_MASS_ERROR:g} % error of the nominal M^-1 (docs/rivals.md)")
def _cbf_robust(scn, res) -> dict:
    return {**_ctc("cbf_robust")(scn, res), "mass_error": ROBUST_MASS_ERROR}


register_preset("cbf_lwnn", "the cbf_qp preset on the nominal drift plus an online LWNN's learned correction "
                            "(docs/rivals.md)")(_ctc("cbf_lwnn"))


@register_preset("ppc", f"prescribed-performance control: funnels from the scenario's BLF k1, k2 to "
                        f"{PPC_RHO_INF[0]:g} k1, {PPC_RHO_INF[1]:g} k2 at {PPC_RATE:g} 1/s; gains from its "
                        f"lambda1, lambda2 and the nominal M_ii(q0) (docs/rivals.md)")
def _ppc(scn, res) -> dict:
    base, _, _ = _blf_base("ppc", scn)
    n = res.n
    per = lambda v: np.broadcast_to(np.asarray(v, float), (n,))  # noqa: E731
    k1, k2, lam1 = per(base["k1"]), per(base["k2"]), per(base["lambda1"])
    m = np.asarray(_nominal_diag(res))
    # T(x) ~ 2 x near 0: alpha1 ~ y_d' - (2 k1_ppc / rho1) e1 and tau ~ -(2 k2_ppc / rho2) e2, so the
    # gains at t = 0 are the BLF's lambda1 (1/s) and M_ii lambda2 (N m s/rad).
    return {"kind": "ppc", "rho1_0": list(map(float, k1)), "rho1_inf": list(map(float, PPC_RHO_INF[0] * k1)),
            "l1": PPC_RATE, "rho2_0": list(map(float, k2)), "rho2_inf": list(map(float, PPC_RHO_INF[1] * k2)),
            "l2": PPC_RATE, "k1": list(map(float, lam1 * k1 / 2)),
            "k2": list(map(float, m * float(base["lambda2"]) * k2 / 2))}


def _blf_base(name: str, scn) -> tuple[dict, dict, dict | None]:
    """The scenario's BLF table, its approximator table, and its LWNN's parameters (defaults
    filled in) if it has an LWNN."""
    from blf_mujoco.approximators import get_approximator
    from blf_mujoco.schema import validate_table

    base = scn.controller.model_dump(mode="python")
    if base.get("kind") != "blf":
        raise scn.error(f"compare.{name}", f"preset {name!r} reuses the scenario's BLF gains, but its "
                                           f"controller is {base.get('kind')!r}: give a [compare.{name}] "
                                           f"table with kind = \"blf\" and its gains")
    own = base.get("approximator") or {"kind": "none"}
    lw = None
    if own.get("kind") == "lwnn":  # its parameters with the defaults filled in
        try:
            lw = validate_table(get_approximator("lwnn").params, own, "controller.approximator")
        except ConfigValueError as exc:
            raise scn.error(exc.key, exc.message) from None
        lw = lw.model_dump(mode="python")
    return base, own, lw


def _blf(name: str):
    def build(scn, res) -> dict:
        base, own, lw = _blf_base(name, scn)
        if name == "blf_none":
            approx = {"kind": "none"}
        elif name == "blf_lwnn":
            approx = own if lw is not None else {"kind": "lwnn"}
        elif name == "blf_composite":  # the LWNN of blf_lwnn; its own composite table if it has one
            approx = copy.deepcopy(own) if lw is not None else {"kind": "lwnn"}
            dt = res.control_dt
            approx.setdefault("composite", {"gain": min(COMPOSITE_GAIN, 0.5 / dt),
                                            "bandwidth": min(COMPOSITE_BANDWIDTH, 0.1 / dt)})
        else:  # blf_rbf: the LWNN's layout, learning rate and projection bound where there is one
            approx = {"kind": "rbf"}
            if lw is not None and lw["layout"] == "online":
                # the same online allocation; a Gaussian of width mu/2 is 0.018 at the LWNN's radius
                approx.update(layout="online", width=lw["mu"] / 2, capacity=lw["capacity"], s_gen=lw["w_gen"])
            elif lw is not None:
                approx["grid_points"] = lw["grid_points"] if lw["layout"] == "grid" else 3
            else:
                approx["grid_points"] = 3
            if lw is not None:
                approx["gamma"] = lw["eta"]
                approx["c_w"] = lw["c_theta"]
        return {**base, "approximator": approx}

    return build


register_preset("blf_lwnn", "BLF (the scenario's gains) with the locally weighted NN")(_blf("blf_lwnn"))
register_preset("blf_composite", f"blf_lwnn with Slotine-Li composite adaptation (gain {COMPOSITE_GAIN:g} 1/s, bandwidth "
                                 f"{COMPOSITE_BANDWIDTH:g} rad/s; docs/composite.md)")(_blf("blf_composite"))
register_preset("blf_none", "BLF (the scenario's gains) with f_hat = 0: no learning (ablation)")(_blf("blf_none"))
register_preset("blf_rbf", "BLF (the scenario's gains) with a Gaussian RBF network (grid, or online like the "
                           "LWNN)")(_blf("blf_rbf"))


# ------------------------------------------------------------------------------ update-law ablations
# (issue 19 item 3; docs/compare.md): blf_lwnn with another learning update. Each keeps the
# scenario's BLF gains and LWNN (the LWNN defaults if it has none); a leakage or composite_learning
# table of the scenario's own LWNN is kept as it is.

#: sigma of the blf_sigma and blf_emod presets (approximators/leakage.py, (L1)-(L2)): per kind, the
#: sigma with the lowest last-period rms e1 among the ok runs of the trial
#: ``python -m blf_mujoco.experiments.leakage`` (two_link_sine, 2 periods; the table is in docs/compare.md).
LEAK_SIGMA = 0.001
EMOD_SIGMA = 0.01
#: Composite learning of the blf_composite_learning preset (approximators/composite_learning.py, (P1)-(P5)):
#: kappa (1/s), the filter's bandwidth (rad/s, that of blf_composite) and the forgetting rate (1/s, a
#: window of about 2 s, a third of the shipped sine references' period), capped for the control period
#: (bandwidth dt <= 0.1, forgetting dt <= 0.1).
CL_KAPPA = 20.0
CL_BANDWIDTH = COMPOSITE_BANDWIDTH
CL_FORGETTING = 0.5


def _blf_update(name: str):
    def build(scn, res) -> dict:
        base, own, lw = _blf_base(name, scn)
        approx = copy.deepcopy(own) if lw is not None else {"kind": "lwnn"}
        dt = res.control_dt
        if name == "blf_composite_learning":
            approx.pop("composite", None)  # one prediction-error update at a time
            approx.setdefault("composite_learning", {"kappa": CL_KAPPA, "bandwidth": min(CL_BANDWIDTH, 0.1 / dt),
                                                     "forgetting": min(CL_FORGETTING, 0.1 / dt)})
        else:
            approx.setdefault("leakage", {"kind": "sigma" if name == "blf_sigma" else "e",
                                          "sigma": LEAK_SIGMA if name == "blf_sigma" else EMOD_SIGMA})
        return {**base, "approximator": approx}

    return build


register_preset("blf_sigma", f"blf_lwnn with sigma-modification, sigma {LEAK_SIGMA:g} (Ioannou & Kokotovic; "
                             f"approximators/leakage.py)")(_blf_update("blf_sigma"))
register_preset("blf_emod", f"blf_lwnn with e-modification, sigma {EMOD_SIGMA:g} (Narendra & Annaswamy; "
                            f"approximators/leakage.py)")(_blf_update("blf_emod"))
register_preset("blf_composite_learning", f"blf_lwnn with Pan-Yu composite learning (interval excitation; kappa "
                                          f"{CL_KAPPA:g} 1/s, bandwidth {CL_BANDWIDTH:g} rad/s, forgetting "
                                          f"{CL_FORGETTING:g} 1/s; Python engine)")(_blf_update("blf_composite_learning"))


# ------------------------------------------------------------------------------ barrier ablations
# blf_lwnn with one or every layer's log barrier replaced by the quadratic V_i = e_i^2 / (2 k_i^2)
# (controllers/blf.py, "Barrier ablations"; docs/compare.md#barrier-ablations): D_i = k_i^2 - e_i^2
# becomes k_i^2 in (11), (13), (19), with the same gains at e = 0. (Other ablation presets, of the
# learning update, are registered apart.)
#: Each barrier-ablation preset: the layers it makes quadratic, and what it is.
BARRIER_ABLATIONS = {
    "blf_quadratic": (("e1", "e2", "e3"), "blf_lwnn with every barrier quadratic: plain backstepping with the "
                                          "same small-signal gains (ablation, docs/compare.md#barrier-ablations)"),
    "blf_no_e1_barrier": (("e1",), "blf_lwnn with the position-error barrier V1 quadratic (ablation, "
                                   "docs/compare.md#barrier-ablations)"),
    "blf_no_e2_barrier": (("e2",), "blf_lwnn with the velocity-error barrier Lambda1 quadratic (ablation, "
                                   "docs/compare.md#barrier-ablations)"),
    "blf_no_torque_barrier": (("e3",), "blf_lwnn with the torque-error barrier Lambda2 quadratic, k3 -> inf "
                                       "(ablation, docs/compare.md#barrier-ablations)"),
}


def _barrier_ablation(name: str):
    layers = BARRIER_ABLATIONS[name][0]

    def build(scn, res) -> dict:
        table = _blf("blf_lwnn")(scn, res)
        table["barrier"] = {**(table.get("barrier") or {}), **{k: "quadratic" for k in layers}}
        return table

    return build


for _name, (_layers, _text) in BARRIER_ABLATIONS.items():
    register_preset(_name, _text)(_barrier_ablation(_name))


# ------------------------------------------------------------------------------ the one rule
def preset_table(name: str, scn, res) -> dict:
    """The controller table of preset ``name`` for this scenario (before [compare.<name>] overrides)."""
    return get_preset(name).build(scn, res)


def controller_table(name: str, scn, res, tables: dict[str, dict], where: str) -> tuple[dict, str]:
    """The controller table that ``name`` means for this scenario (module docstring), and what it
    is (for the tables' headings). ``tables``: the ``[compare.<name>]`` tables that apply (the
    scenario's, or a suite's over them); ``where`` names them in errors (``compare``,
    ``benchmark.compare``). Errors are ScenarioErrors of ``scn``'s source."""
    from blf_mujoco import controllers, plugins
    from blf_mujoco.schema import validate_table

    over = tables.get(name, {})
    if name in PRESETS:
        try:
            preset = preset_table(name, scn, res)
        except ScenarioError:
            if "kind" not in over:
                raise
            preset = None
        if preset is not None and over.get("kind", preset["kind"]) == preset["kind"]:
            return merge(preset, over), PRESETS.get(name).description
    if over:
        if "kind" not in over:
            raise scn.error(f"{where}.{name}", "missing required key: kind (not a preset, so the table is a "
                                               "whole controller)")
        return copy.deepcopy(over), f"the [{where}.{name}] table"
    if ":" not in name:
        plugins.ensure("controllers", name, "--controllers")
    if name in controllers.controller_kinds():
        entry = controllers.get_controller(name)
        try:
            validate_table(entry.params, {"kind": name}, "controller")
        except ConfigValueError as exc:
            need = exc.key.removeprefix("controller.") if exc.key.startswith("controller.") else exc.key
            raise scn.error(f"{where}.{name}", f"controller {name!r} has no preset and no default for {need!r}: "
                                               f"give a [{where}.{name}] table with its parameters") from None
        return {"kind": name}, f"{entry.description} (its defaults)"
    raise scn.error("", f"--controllers: unknown controller {name!r}; presets: {', '.join(PRESETS.keys_in_order())}"
                        + (f"; [{where}] tables: {', '.join(tables)}" if tables else "")
                        + f"; controller kinds: {', '.join(controllers.controller_kinds())}")
