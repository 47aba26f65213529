"""The barrier ablations of the BLF law (controllers/blf.py, "Barrier ablations"; docs/compare.md#barrier-ablations):
a quadratic layer is the log layer's first-order expansion near e = 0, never breaks down, and its
e3 map is the exact linear one; the ablation table of a benchmark suite (``[benchmark.ablation]``)."""

import numpy as np
import pytest

from blf_mujoco import arms
from blf_mujoco.approximators.zero import Zero
from blf_mujoco.controllers.blf import BLFController
from blf_mujoco.errors import BarrierBreach, ConfigValueError
from blf_mujoco.plant import NominalModel
from blf_mujoco.references import RefSample

GAINS = dict(lambda1=[2.0], lambda2=5.0, lambda3=7.0, k1=[0.5], k2=[0.6], k3=[9.0])
QUAD = {"e1": "quadratic", "e2": "quadratic", "e3": "quadratic"}


def _controller(barrier=None, dt=0.001, mass_scale=1.0, **kw):
    nominal = NominalModel(arms.compile_nominal(arms.get_model("one_link").builder(), mass_scale))
    return BLFController(1, dt, nominal, Zero(1), **{**GAINS, **kw}, barrier=barrier)


def _ref(yd=0.0, yd_dot=0.0, yd_ddot=0.0):
    r = RefSample(1)
    r.yd[:], r.yd_dot[:], r.yd_ddot[:] = yd, yd_dot, yd_ddot
    return r


def _first_step(c, e1, e2):
    """xi, s, tau_r of the first step at e1, e2 (y_d = 0 at rest, so alpha1 = -lambda1 e1)."""
    ref = _ref()
    q, qd = np.array([e1]), np.array([e2 - 2.0 * e1])
    c.reset(q, qd, ref)
    tau = np.zeros(1)
    c.compute(0.0, q, qd, ref, tau)
    return float(c.xi[0]), float(c.s[0]), float(c.tau_r[0])


def test_a_quadratic_layer_is_the_log_layers_first_order_expansion():
    """Each layer alone and all three: the quadratic law's xi, s and tau_r differ from the log law's
    by O(e^3) near e = 0 (the difference shrinks 8-fold when e halves), and equal (11), (13), (12)
    with D_i = k_i^2."""
    for layers in (("e1",), ("e2",), ("e1", "e2"), ("e1", "e2", "e3")):
        barrier = {k: ("quadratic" if k in layers else "log") for k in ("e1", "e2", "e3")}
        diffs = []
        for eps in (1e-2, 5e-3, 2.5e-3):
            e1, e2 = 0.3 * eps, 0.5 * eps
            log = np.array(_first_step(_controller(), e1, e2))
            quad = np.array(_first_step(_controller(barrier), e1, e2))
            diffs.append(np.abs(quad - log))
            d1 = 0.25 if "e1" in layers else 0.25 - e1**2
            d2 = 0.36 if "e2" in layers else 0.36 - e2**2
            xi = e2 / d2
            s = xi / 2 - (-2.0 * (e2 - 2.0 * e1)) + d2 * e1 / d1
            np.testing.assert_allclose(quad, [xi, s, -5.0 * e2 - s], rtol=1e-12, atol=1e-15)
        assert (diffs[0] > 0).any()
        for a, b in zip(diffs, diffs[1:]):
            ratio = a[diffs[0] > 0] / b[diffs[0] > 0]
            assert np.all((ratio > 7.5) & (ratio < 8.5)), (layers, ratio)
        assert np.all(diffs[-1] < 1e-6)


def test_the_quadratic_e3_map_is_exact_and_unbounded():
    """e3 quadratic: per period exactly e3 <- e3 exp(-lambda3 dt) - k3^2 u dt (the split's exact
    decay, then the exact solution of e3' = -k3^2 u), and e3 leaves (-k3, k3) where the log's
    e3 cannot; e1 and e2 keep their log barriers."""
    dt = 0.01
    c = _controller({"e1": "log", "e2": "log", "e3": "quadratic"}, dt=dt)
    log = _controller(dt=dt)
    ref = _ref()
    q, qd = np.array([0.0]), np.array([0.5])  # e1 = 0, e2 = 0.5: xi = 0.5 / 0.11, M = 1
    for ctl in (c, log):
        ctl.reset(q, qd, ref)
    tau = np.zeros(1)
    e3, decay, k3 = 0.0, np.exp(-7.0 * dt), 9.0
    for i in range(40):
        c.compute(i * dt, q, qd, ref, tau)
        log.compute(i * dt, q, qd, ref, tau)
        e3 = e3 * decay - k3 * (k3 * dt) * c.u[0]
        assert c.e3_state[0] == e3  # bit for bit
        assert abs(log.e3_state[0]) < k3
    assert abs(e3) > k3
    assert c.barriers.keys() == {"e1", "e2"} and log.barriers.keys() == {"e1", "e2", "e3"}


def test_a_quadratic_layer_never_breaks_down():
    ref = _ref()
    tau = np.zeros(1)
    c = _controller(QUAD)
    c.reset(np.array([0.0]), np.array([0.0]), ref)
    assert c.barriers == {}
    for q, qd in ((0.5, 0.0), (3.0, 0.0), (0.0, -0.7), (2.0, 40.0)):  # far beyond k1 = 0.5, k2 = 0.6
        c.compute(0.0, np.array([q]), np.array([qd]), ref, tau)
        assert np.isfinite(tau).all() and np.isfinite(c.xi).all()
    e2_only = _controller({"e1": "log", "e2": "quadratic", "e3": "log"})
    e2_only.reset(np.array([0.0]), np.array([0.0]), ref)
    e2_only.compute(0.0, np.array([0.0]), np.array([-0.7]), ref, tau)  # |e2| > k2: no barrier there
    with pytest.raises(BarrierBreach) as exc:
        e2_only.compute(0.0, np.array([0.5]), np.array([0.0]), ref, tau)  # |e1| = k1: still a barrier
    assert exc.value.signal == "e1"
    # the held-barrier fallback holds only the log layers: a quadratic e2 enters as it is
    e1_only = _controller({"e1": "quadratic", "e2": "log", "e3": "log"})
    e1_only.reset(np.array([0.0]), np.array([0.0]), ref)
    e1_only.fallback(0.0, np.array([0.9]), np.array([0.0]), ref, tau)  # e1 = 0.9 > k1, e2 = 1.8 > k2
    assert e1_only.alpha1[0] == pytest.approx(-1.8)  # e1 not held
    assert e1_only.xi[0] == pytest.approx(0.99 * 0.6 / (0.36 * (1 - 0.99**2)))  # e2 held at 0.99 k2


def test_tau_zero_needs_no_bound_on_a_quadratic_e3():
    ref = _ref(yd=0.3)
    q = np.array([0.3])
    small = {"e3_init": "tau_zero", "k3": [1e-3]}
    with pytest.raises(ConfigValueError, match="e3_init"):
        _controller(**small).reset(q, np.array([0.5]), ref)
    c = _controller({"e1": "log", "e2": "log", "e3": "quadratic"}, **small)
    c.reset(q, np.array([0.5]), ref)
    tau = np.zeros(1)
    c.compute(0.0, q, np.array([0.5]), ref, tau)
    assert abs(tau[0]) < 1e-12


def test_a_bad_barrier_is_an_error():
    with pytest.raises(ConfigValueError, match="controller.barrier"):
        _controller({"e1": "log", "e2": "cubic", "e3": "log"})
    with pytest.raises(ConfigValueError, match="controller.barrier"):
        _controller({"e1": "log"})


# ------------------------------------------------------------------ the ablation table of a suite
TINY = '''[benchmark]
name = "tiny_ablation"
arms = ["paper_one_link"]
controllers = ["blf_lwnn", "blf_quadratic", "blf_no_torque_barrier"]
seeds = 2
set = ["sim.t_end=2", "metrics.settle_time=1"]
[benchmark.ablation]
description = "A tiny ablation."
controllers = ["blf_quadratic", "blf_no_torque_barrier"]
[benchmark.conditions.model_error]
set = ["nominal.mass_scale=0.8", "plant.random.mass_scale=[0.9, 1.1]"]
[benchmark.conditions.tight]
set = ["constraints.tau_d=2.0"]
'''


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from blf_mujoco import benchmark

    root = tmp_path_factory.mktemp("ablation")
    suite = root / "tiny.toml"
    suite.write_text(TINY)
    docs = root / "docs" / "ablation.md"
    s = benchmark.run_benchmark(suite, root / "out", workers=2, progress=False, docs=docs,
                                command="blf-mujoco benchmark tiny.toml --docs docs/ablation.md")
    import csv

    with open(root / "out" / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return s, root, docs, rows


def test_the_ablation_table_contrasts_each_row_with_the_reference(tiny):
    from blf_mujoco import stats

    s, root, _, rows = tiny
    abl = s["ablation"]
    assert [(c["condition"], c["controller"]) for c in abl] == [
        (cond, ctrl) for cond in ("model_error", "tight") for ctrl in ("blf_lwnn", "blf_quadratic", "blf_no_torque_barrier")]
    assert (root / "out" / "ablation.csv").is_file()
    for c in abl:
        mine = sorted((r for r in rows if r["condition"] == c["condition"] and r["controller"] == c["controller"]),
                      key=lambda r: int(r["seed"]))
        assert c["valid"] == len(mine) == (2 if c["condition"] == "model_error" else 1)
        # each event and figure is recomputed here from results.csv
        assert c["violated_q"] == sum(int(r["violations_q"]) > 0 for r in mine)
        assert c["violated_qd"] == sum(int(r["violations_qd"]) > 0 for r in mine)
        assert c["breakdown"] == sum(r["breakdown_time"] != "" for r in mine)
        assert c["rms_e1_settled_median"] == pytest.approx(float(np.median([float(r["rms_e1_settled"]) for r in mine])),
                                                           rel=1e-5)
        assert c["tau_demand_median"] == pytest.approx(float(np.median([int(r["tau_demand_steps"]) for r in mine])))
        if c["controller"] == "blf_lwnn":
            assert c["pairs"] == 0 and c["breakdown_p"] is None
            continue
        ref = sorted((r for r in rows if r["condition"] == c["condition"] and r["controller"] == "blf_lwnn"),
                     key=lambda r: int(r["seed"]))
        assert c["pairs"] == len(ref)
        a, b = [r["breakdown_time"] != "" for r in mine], [r["breakdown_time"] != "" for r in ref]
        assert (c["breakdown_only_this"], c["breakdown_only_reference"], c["breakdown_p"]) == stats.mcnemar(a, b)
        d, _ = stats.wilcoxon([float(r["rms_e1_settled"]) for r in mine], [float(r["rms_e1_settled"]) for r in ref])
        assert c["rms_e1_settled_delta"] == pytest.approx(d, rel=1e-5)
    # the law with quadratic barriers never breaks down; the paper's law does under the tight bound
    tight = {c["controller"]: c for c in abl if c["condition"] == "tight"}
    assert tight["blf_quadratic"]["breakdown"] == 0 and tight["blf_lwnn"]["breakdown"] == 1
    assert tight["blf_quadratic"]["breakdown_only_reference"] == 1


def test_the_page_has_the_ablation_section(tiny):
    s, root, docs, _ = tiny
    page = docs.read_text()
    for text in ("## Ablation: `blf_quadratic`, `blf_no_torque_barrier` against `blf_lwnn`", "A tiny ablation.",
                 "### `model_error` on `paper_one_link`", "### `tight` on `paper_one_link`",
                 "| controller | runs | q violated | q' violated | breakdown | torque-demand steps | settled rms e1 (rad) |",
                 "| `blf_lwnn` (reference) | 2 |", "### What each change does, against `blf_lwnn`"):
        assert text in page, text
    assert page.index("## Ablation") < page.index("## Failures per arm")
    assert (root / "out" / "benchmark.md").read_text().count("## Ablation") == 1
    row = next(x for x in page.splitlines() if x.startswith("| `blf_quadratic` | 1 |"))  # the tight condition
    assert "| no; +0 / -1, p 1 |" in row  # breakdown: only the reference broke down
    assert "| yes |" in row  # q violated, as the reference: no discordant pair shown
    two = next(x for x in page.splitlines() if x.startswith("| `blf_quadratic` | 2 |"))  # model_error, 2 seeds
    assert "0/2 (0-84 %)" in two


BAD_ABLATION = [
    ('[benchmark.ablation]\ncontrollers = ["blf_none"]\nbogus = 1\n', "benchmark.ablation.bogus"),
    ('[benchmark.ablation]\ncontrollers = []\n', "benchmark.ablation.controllers"),
    ('[benchmark.ablation]\ncontrollers = ["blf_quadratic"]\n', "benchmark.ablation.controllers[0]"),
    ('[benchmark.ablation]\ncontrollers = ["blf_lwnn"]\n', "benchmark.ablation.controllers[0]"),
    ('[benchmark.ablation]\ncontrollers = ["blf_none", "blf_none"]\n', "benchmark.ablation.controllers[1]"),
    ('[benchmark.ablation]\ncontrollers = ["blf_none"]\nconditions = ["nope"]\n', "benchmark.ablation.conditions[0]"),
]


@pytest.mark.parametrize("table,key", BAD_ABLATION, ids=[k for _, k in BAD_ABLATION])
def test_a_bad_ablation_table_is_one_error_naming_its_key(tmp_path, table, key):
    from blf_mujoco import benchmark
    from blf_mujoco.errors import ScenarioError

    f = tmp_path / "s.toml"
    f.write_text('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["blf_lwnn", "blf_none"]\n'
                 + table + '[benchmark.conditions.nominal]\nset = []\n')
    with pytest.raises(ScenarioError) as exc:
        benchmark.load(f)
    assert exc.value.key == key and "\n" not in str(exc.value)
    f.write_text('[benchmark]\nname = "x"\narms = ["paper_one_link"]\ncontrollers = ["pd", "blf_none"]\n'
                 '[benchmark.ablation]\ncontrollers = ["blf_none"]\n[benchmark.conditions.nominal]\nset = []\n')
    with pytest.raises(ScenarioError, match="benchmark.reference"):  # blf_lwnn, the default, is not in the suite
        benchmark.load(f)


def test_the_ablation_suite_validates():
    from pathlib import Path

    from blf_mujoco import benchmark, presets
    from blf_mujoco.benchmark.ablation import ablation_conditions

    cfg, _, arms = benchmark.load(Path(__file__).parent.parent / "scenarios" / "benchmarks" / "ablation.toml")
    assert list(arms) == ["paper_one_link", "two_link_sine", "panda_sine"]
    assert set(presets.BARRIER_ABLATIONS) <= set(cfg.ablation.controllers) and cfg.reference == "blf_lwnn"
    assert list(cfg.conditions) == ["model_error", "position", "speed", "torque", "infeasible"]
    assert ablation_conditions(cfg) == list(cfg.conditions) and cfg.set == ["sim.t_end=8", "metrics.settle_time=3"]
