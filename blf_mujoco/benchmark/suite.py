"""The suite format: ``[benchmark]`` validated strictly, shipped suites found by name, each arm's
scenario file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from blf_mujoco import presets, shipped
from blf_mujoco.batch.points import TUNING_SEED_BASE
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.schema import SafeName, StrictModel, validate_table

#: The shipped suites (package data): ``blf-mujoco benchmark NAME`` finds ``NAME.toml`` here.
SUITES_DIR = shipped.SUITES_DIR
#: The level of each binding kind by default (a fraction of its bound).
DEFAULT_LEVEL = {"position": 0.97, "speed": 0.97, "torque": 1.0, "infeasible": 1.1}


class ConditionCfg(StrictModel):
    description: str = ""
    set: list[str] = Field(default_factory=list)  # --set overrides of this condition
    seeds: int | None = Field(default=None, ge=1, le=TUNING_SEED_BASE)  # this condition's seeds (default: the suite's) if it is random
    arm_set: dict[str, list[str]] = Field(default_factory=dict)  # this condition's overrides for one arm
    bind: Literal["position", "speed", "torque", "infeasible"] | None = None  # blf_mujoco/binding.py
    level: float | None = Field(default=None, gt=0, le=2)  # of the bound (default: DEFAULT_LEVEL)


class AblationCfg(StrictModel):
    """``[benchmark.ablation]``: the rows the page contrasts with ``benchmark.reference``, on the
    failure kinds apart and the tracking (:mod:`blf_mujoco.benchmark.ablation`)."""

    description: str = ""
    controllers: list[str] = Field(min_length=1)  # each one of benchmark.controllers, not the reference
    conditions: list[str] = Field(default_factory=list)  # of benchmark.conditions; [] = every one


class BenchmarkCfg(StrictModel):
    name: SafeName
    description: str = ""
    ablation: AblationCfg | None = None  # the page's ablation table (benchmark/ablation.py)

    arms: list[str] = Field(min_length=1)
    controllers: list[str] = Field(min_length=1)
    conditions: dict[str, ConditionCfg] = Field(min_length=1)
    seeds: int = Field(default=30, ge=1, le=TUNING_SEED_BASE)  # 0 .. seeds - 1: never a tuning seed
    reference: str = "blf_lwnn"
    set: list[str] = Field(default_factory=list)
    arm_set: dict[str, list[str]] = Field(default_factory=dict)
    compare: dict[str, dict[str, Any]] = Field(default_factory=dict)
    #: ``[benchmark.arm_compare.<arm>.<name>]``: a controller table for one arm (over ``compare``), e.g.
    #: the gains ``blf-mujoco tune`` found on that arm (docs/tuning.md)
    arm_compare: dict[str, dict[str, dict[str, Any]]] = Field(default_factory=dict)


class BenchmarkFile(StrictModel):
    benchmark: BenchmarkCfg


@dataclass
class Cell:
    """One (condition, arm): its overrides (binding included), whether its world is random, the
    seeds it runs, and how close its reference comes to each bound."""

    condition: str
    arm: str
    arm_file: Path
    overrides: list[str]
    random: bool
    seeds: range
    activity: dict[str, float] = field(default_factory=dict)


def locate(name_or_path: str | Path) -> Path:
    """A suite argument as a file: an existing path, else a shipped suite by name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name[:-5] if p.name.endswith(".toml") else p.name
    shipped = SUITES_DIR / f"{stem}.toml"
    return shipped if str(p.parent) in ("", ".") and shipped.is_file() else p


def shipped_suites() -> list[str]:
    return sorted(p.stem for p in SUITES_DIR.glob("*.toml"))


def load(path: str | Path) -> tuple[BenchmarkCfg, Path, dict[str, Path]]:
    """Read and validate a suite; returns the config, its path and each arm's scenario file."""
    from blf_mujoco import scenario as scn_mod
    from blf_mujoco.schema import is_safe_name

    path = locate(path)
    source = str(path)
    if not path.is_file():
        raise ScenarioError(source, "", f"no such suite file (shipped suites: {', '.join(shipped_suites())})")
    table = scn_mod.read_toml(path, source)
    try:
        cfg = validate_table(BenchmarkFile, table, "").benchmark
    except ConfigValueError as exc:
        raise ScenarioError(source, exc.key, exc.message) from None
    arms: dict[str, Path] = {}
    for i, arm in enumerate(cfg.arms):
        rel = path.parent / arm
        f = rel if rel.is_file() else scn_mod.locate(arm)
        if not Path(f).is_file():
            raise ScenarioError(source, f"benchmark.arms[{i}]", f"no such scenario: {arm!r} (shipped: "
                                f"{', '.join(s for s in scn_mod.shipped_scenarios() if '/' not in s)})")
        if arm in arms:
            raise ScenarioError(source, f"benchmark.arms[{i}]", f"{arm!r} appears twice")
        arms[arm] = Path(f).resolve()
    for key in cfg.arm_set:
        if key not in arms:
            raise ScenarioError(source, f"benchmark.arm_set.{key}", "not one of benchmark.arms")
    for cname, cond in cfg.conditions.items():
        if not is_safe_name(cname):
            raise ScenarioError(source, f"benchmark.conditions.{cname}",
                                "a condition name may contain only letters, digits, '_', '.', '-'")
        for key in cond.arm_set:
            if key not in arms:
                raise ScenarioError(source, f"benchmark.conditions.{cname}.arm_set.{key}", "not one of benchmark.arms")
    for name in cfg.compare:
        if not is_safe_name(name):
            raise ScenarioError(source, f"benchmark.compare.{name}",
                                "a controller name may contain only letters, digits, '_', '.', '-'")
        if "kind" not in cfg.compare[name] and name not in presets.preset_names():
            raise ScenarioError(source, f"benchmark.compare.{name}", "missing required key: kind (not a preset)")
    for arm, tables in cfg.arm_compare.items():
        if arm not in arms:
            raise ScenarioError(source, f"benchmark.arm_compare.{arm}", "not one of benchmark.arms")
        for name, table in tables.items():
            where = f"benchmark.arm_compare.{arm}.{name}"
            if not is_safe_name(name):
                raise ScenarioError(source, where, "a controller name may contain only letters, digits, '_', '.', '-'")
            if "kind" not in table and name not in presets.preset_names() and "kind" not in cfg.compare.get(name, {}):
                raise ScenarioError(source, where, "missing required key: kind (not a preset)")
    if len(set(cfg.controllers)) != len(cfg.controllers):
        raise ScenarioError(source, "benchmark.controllers", "a controller appears twice")
    if cfg.reference not in cfg.controllers and "reference" in table.get("benchmark", {}):
        raise ScenarioError(source, "benchmark.reference", f"{cfg.reference!r} is not one of benchmark.controllers")
    if cfg.ablation is not None:
        _check_ablation(cfg, source)
    return cfg, path, arms


def _check_ablation(cfg: BenchmarkCfg, source: str) -> None:
    """``[benchmark.ablation]`` names controllers and conditions of the suite, each once, and the
    reference it contrasts them with is a controller of the suite."""
    if cfg.reference not in cfg.controllers:
        raise ScenarioError(source, "benchmark.ablation", f"contrasts its controllers with benchmark.reference = "
                                                          f"{cfg.reference!r}, which is not one of benchmark.controllers")
    for key, names, known in (("controllers", cfg.ablation.controllers, cfg.controllers),
                              ("conditions", cfg.ablation.conditions, list(cfg.conditions))):
        for i, name in enumerate(names):
            if name not in known:
                raise ScenarioError(source, f"benchmark.ablation.{key}[{i}]", f"{name!r} is not one of "
                                    f"benchmark.{key} ({', '.join(known)})")
            if name in names[:i]:
                raise ScenarioError(source, f"benchmark.ablation.{key}[{i}]", f"{name!r} appears twice")
            if key == "controllers" and name == cfg.reference:
                raise ScenarioError(source, f"benchmark.ablation.{key}[{i}]", f"{name!r} is the reference it is "
                                    f"contrasted with")



#: The suite format (the shipped suites' README.md), printed at the end of every generated page.
SUITE_FORMAT = (SUITES_DIR / "README.md").read_text(encoding="utf-8") if (SUITES_DIR / "README.md").is_file() else ""
