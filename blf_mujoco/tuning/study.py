"""``blf-mujoco tune SCENARIO --controller NAME``: a controller's gains searched by optuna's TPE on
the scenario's own runs (docs/tuning.md).

The objective of one set of gains is the mean, over the *tuning seeds*, of one score per run:

    score = min(rms_e1_normalised, 10)            if the run is ok
          = FAIL_PENALTY + min(rms_e1_normalised, 10)   if it failed (a violation, a breakdown, a
                                                  divergence, a rejected torque, an error)
          = NO_RUN_PENALTY                         if it did not run (outside the law's domain, ...)

with rms_e1_normalised the settled rms e1 over the reference's amplitude, the moving joints'
mean (the benchmark's normalised tracking; rms e1 settled in rad where no joint moves). Any failure
outweighs any tracking, so a passing set of gains always beats a failing one, and among failing
ones the fewer failures win.

The tuning seeds are ``TUNING_SEED_BASE + 0, 1, ...``: disjoint from the seeds a benchmark
evaluates (``0 .. seeds - 1``, at most ``TUNING_SEED_BASE``), so that the tuned gains are scored on
draws they were not chosen on. A scenario that draws nothing runs one seed.

The budget is ``--trials`` sets of gains for every controller, the BLF included, plus the
controller's own table (the *default*), run first: the tuned table is the best of the trials and
the default, so it never scores worse than the default on the tuning seeds.

Determinism and resume: the study lives in ``OUT/study.journal`` (optuna's journal storage) and
every run in ``OUT/runs/<key>/`` (the batch's fingerprinted folders, blf_mujoco/batch/). Trials are
asked ``ASK_BATCH`` at a time, whatever ``--workers`` is, and the sampler is reseeded before each ask
from the seed and the number of trials so far, so the sequence of trials is a function of the
inputs alone: the same command gives the same tuned table, interrupted and resumed or not. A study
of another scenario, controller, space, seeds or code is refused (one line), never mixed in.
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from pathlib import Path

from blf_mujoco import batch, outputs, presets, sweep
from blf_mujoco.errors import ConfigValueError, ScenarioError
from blf_mujoco.schema import SafeName, Tunable, check_safe_name
from blf_mujoco.tuning.space import Gain, apply, check_bases, space_for

#: The first tuning seed; a benchmark's seeds are 0 .. seeds - 1 < this (benchmark/suite.py).
TUNING_SEED_BASE = batch.TUNING_SEED_BASE
#: Added to a failed run's score: more than any tracking score (which is capped at TRACK_CAP).
FAIL_PENALTY = 100.0
#: The score of a run that did not run (outside the law's domain, invalid, crashed).
NO_RUN_PENALTY = 1000.0
#: Tracking scores above this are taken as this (a diverging run must not dominate the mean).
TRACK_CAP = 10.0
#: Trials asked, and run in parallel, at a time (independent of --workers: see the module docstring).
ASK_BATCH = 4
#: The TPE's random start: this many trials (at most a quarter of the budget, at least 4).
STARTUP = 10


def score(row: dict) -> tuple[float, bool]:
    """One run's score (module docstring) and whether it failed (or did not run)."""
    status = row.get("status")
    if status in batch.NO_METRICS:
        return NO_RUN_PENALTY, True
    track = _num(row.get("rms_e1_normalised"))
    if track is None:
        track = _num(row.get("rms_e1_settled"))
    track = TRACK_CAP if track is None else min(track, TRACK_CAP)
    failed = str(row.get("failed")).lower() == "true" or status != "ok"
    return (FAIL_PENALTY + track if failed else track), failed


def _num(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _sampler(seed: int, done: int, trials: int):
    import optuna

    return optuna.samplers.TPESampler(seed=(seed * 1_000_003 + done) % 2**32, multivariate=True, constant_liar=True,
                                      n_startup_trials=max(4, min(STARTUP, trials // 4)))


class Tuner:
    """One tuning study (the module docstring): the base scenario, the controller's base table,
    the space, the seeds; :meth:`run` runs or resumes it into ``out``."""

    def __init__(self, scenario, controller: str, trials: int, seeds: int = 3, overrides: list[str] | None = None,
                 ranges: dict[str, Tunable] | None = None, seed: int = 0, name: str | None = None):
        from blf_mujoco import scenario as scn_mod
        from blf_mujoco.benchmark.runs import is_random

        if trials < 1:
            raise ConfigValueError("--trials", f"must be at least 1, got {trials}")
        if seeds < 1:
            raise ConfigValueError("--seeds", f"must be at least 1, got {seeds}")
        if isinstance(scenario, tuple):  # (table, source): a scenario not in a file (init --tune)
            self.table_in, self.path = scenario[0], Path(scenario[1])
        else:
            self.table_in, self.path = None, scn_mod.locate(scenario)
        self.overrides = list(overrides or [])
        self.scn = self._load(self.overrides)
        self.source = self.scn.source
        res = scn_mod.resolve(self.scn)
        self.controller = controller
        self.table, self.what = presets.controller_table(controller, self.scn, res, self.scn.cfg.compare, "compare")
        try:
            self.space: list[Gain] = space_for(self.table, ranges)
            check_bases(self.table, self.space)
        except ConfigValueError as exc:
            raise ScenarioError(self.source, exc.key, exc.message) from None
        self.random = is_random(res)
        self.seeds = [TUNING_SEED_BASE + i for i in range(seeds if self.random else 1)]
        self.trials = int(trials)
        self.seed = int(seed)
        tuned = name or f"{controller.replace(':', '_').replace('/', '_')}_tuned"
        try:
            self.name: SafeName = check_safe_name(tuned)
        except ValueError as exc:
            raise ScenarioError(self.source, "--name", str(exc)) from None

    # -- the runs of one set of gains
    def _load(self, overrides: list[str]):
        from blf_mujoco import scenario as scn_mod

        if self.table_in is not None:
            return scn_mod.load_table(self.table_in, overrides, str(self.path))
        return scn_mod.load(self.path, overrides)

    def _scenario(self, table: dict, seed: int):
        from blf_mujoco import scenario as scn_mod

        scn = self._load([*self.overrides, f"scenario.seed={seed}"])
        d = scn.to_dict()
        d["controller"] = table
        return scn_mod.from_dict(d, f"{scn.source} [tune {self.controller}]")

    def spec(self) -> dict:
        """What the study depends on: a stored study with another spec is not resumed."""
        from blf_mujoco import scenario as scn_mod

        res = scn_mod.resolve(self._scenario(self.table, self.seeds[0]))
        d = res.to_dict()
        fp = batch.fingerprint(scn_mod.to_toml(d), d, ())
        return {"scenario": fp["scenario"], "controller": self.controller,
                "table": self.table, "space": [[g.name, g.tunable.low, g.tunable.high, g.tunable.log, g.tunable.relative]
                                               for g in self.space],
                "seeds": self.seeds, "trials_seed": self.seed, "ask_batch": ASK_BATCH, "code": fp["code"],
                "files": fp["files"]}

    def run(self, out: Path, workers: int | None = None, progress: bool = True, yes: bool = False) -> dict:
        import optuna
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        out = Path(out)
        n_runs = (self.trials + 1) * len(self.seeds)
        batch.check_size(n_runs, yes, "runs ((trials + 1) x seeds)", self.source, "--trials")
        batch.check_workers(workers, yes)
        spec = self.spec()
        t0 = time.perf_counter()
        ex = batch.Executor("local", workers, allow_more=yes, keep_pool=True)  # one pool for every round
        fh = None
        try:
            outputs.claim_folder(out, "tune", self.name, self.source)
            fh = batch.lock(out)
            batch.cleanup(out)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
                study = optuna.create_study(study_name=self.name, storage=storage, direction="minimize",
                                            load_if_exists=True, sampler=_sampler(self.seed, 0, self.trials))
                old = study.user_attrs.get("spec")
                if old is None and study.trials:
                    raise ScenarioError(self.source, "--out", f"{out} holds a study without its spec: give another folder")
                if old is not None and old != json.loads(json.dumps(spec, default=float)):
                    what = [k for k in spec if json.dumps(old.get(k), default=float) != json.dumps(spec[k], default=float)]
                    raise ScenarioError(self.source, "--out", f"{out} holds a study of another {', '.join(what)}: give "
                                                              f"another folder (or remove it yourself)")
                if old is None:
                    study.set_user_attr("spec", json.loads(json.dumps(spec, default=float)))
                b = batch.Batch(out, "tune", self.name, self.source, lambda p, r: sweep.row(p.label, p.key, r),
                                label_in_key=True)
                bar = batch.progress_bar(progress, self.name, n_runs)
                try:
                    self._evaluate(b, ex, [("default", self.table)], bar)
                    self._optimise(study, b, ex, bar)
                finally:
                    if bar is not None:
                        bar.close()
                # every run of the study once more, all resumed from their folders: the whole results.csv
                done = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
                items = [("default", self.table)] + [(t.number, apply(self.table, self.space, t.params)) for t in done]
                results = self._evaluate(b, ex, items, None)  # writes results.csv: every run
        finally:
            ex.close()
            if fh is not None:
                fh.close()
        return self._finish(out, done, results, time.perf_counter() - t0)

    def _optimise(self, study, b, ex, bar) -> None:
        import optuna

        while True:
            trials = study.get_trials(deepcopy=False)
            done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
            waiting = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]  # asked, not told
            if len(done) >= self.trials and not waiting:
                return
            asked: list[tuple[int, dict]] = [(t.number, t.params) for t in waiting]  # an interrupted round:
            # the same gains again (their runs resume from their folders)
            while len(asked) < ASK_BATCH and len(done) + len(asked) < self.trials:
                study.sampler = _sampler(self.seed, len(done) + len(asked), self.trials)
                trial = study.ask()
                for g in self.space:
                    trial.suggest_float(g.name, g.tunable.low, g.tunable.high, log=g.tunable.log)
                asked.append((trial.number, trial.params))
            results = self._evaluate(b, ex, [(num, apply(self.table, self.space, p)) for num, p in asked], bar)
            for (num, _), r in zip(asked, results):
                study.tell(num, r["value"])

    def _evaluate(self, b, ex, items: list[tuple[object, dict]], bar) -> list[dict]:
        """Run every (trial, table) on every tuning seed; one result per table: its value, its
        failed runs, its tracking and its first failure's reason."""

        def prepared():
            i = 0
            for label, table in items:
                for seed in self.seeds:
                    lab = {"trial": label, "seed": seed}
                    try:
                        sub = self._scenario(table, seed)
                    except ScenarioError as exc:
                        yield b.prepare(i, lab, exc, self.source)
                    else:
                        yield b.prepare(i, lab, sub, self.source)
                    i += 1

        got: list[dict] = []

        def on_row(r: dict) -> None:
            got.append(r)
            if bar is not None:
                bar.update(1)

        b.run(prepared(), ex, on_row)
        k = len(self.seeds)
        results = []
        for j in range(len(items)):
            mine = got[j * k:(j + 1) * k]
            scores = [score(r) for r in mine]
            first = next((r for r, (_, f) in zip(mine, scores) if f), None)
            reason = None
            if first is not None:
                reason = f"seed {first['seed']}: {first.get('status')}" + (
                    f" ({first.get('stop_reason') or first.get('error')})" if first.get("stop_reason") or first.get("error") else "")
            tracks = [_num(r.get("rms_e1_normalised")) for r in mine]
            results.append({"value": float(sum(s for s, _ in scores) / k), "failed": sum(f for _, f in scores),
                            "runs": k, "tracking": (float(sum(x for x in tracks if x is not None) / len(tracks))
                                                    if tracks and all(x is not None for x in tracks) else None),
                            "reason": reason})
        return results

    # -- the outputs
    def _finish(self, out: Path, done: list, results: list[dict], wall: float) -> dict:
        default, tried = results[0], results[1:]
        j = min(range(len(done)), key=lambda i: (tried[i]["value"], done[i].number))
        best, chosen = done[j], tried[j]
        use_default = default["value"] <= chosen["value"]
        tuned = self.table if use_default else apply(self.table, self.space, best.params)
        if use_default:
            chosen = default
        passed = chosen["failed"] == 0
        trials_rows = [{"trial": "default", **{k: default[k] for k in ("value", "failed", "tracking", "reason")},
                        **{g.name: None for g in self.space}}]
        for t, r in zip(done, tried):
            trials_rows.append({"trial": t.number, **{k: r[k] for k in ("value", "failed", "tracking", "reason")}, **t.params})
        _write_csv(out / "trials.csv", trials_rows)
        summary = {"name": self.name, "scenario": str(self.path), "overrides": self.overrides,
                   "controller": self.controller, "base": self.what, "trials": len(done), "seeds": self.seeds,
                   "space": [g.describe() for g in self.space], "default": default,
                   "best_trial": None if use_default else best.number, "best": chosen, "passed": passed,
                   "table": tuned, "wall_s": wall}
        outputs.write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
        outputs.write_atomic(out / "tuned.toml", tuned_toml(self, summary))
        return summary


def tuned_toml(t: Tuner, s: dict) -> str:
    """The ``[compare.<name>]`` table of the tuned gains, with how it was found."""
    from blf_mujoco.scenario import to_toml

    seeds = t.seeds
    where = f"seeds {seeds[0]}..{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
    best = s["best"]
    head = [f"# Tuned by blf-mujoco tune {t.path.name} --controller {t.controller} --trials {t.trials} "
            f"--seeds {len(seeds)} --seed {t.seed}" + "".join(f" --set {o}" for o in t.overrides),
            f"# {s['trials']} TPE trials and the default ({t.what}) on tuning {where}; searched: "
            + "; ".join(s["space"]),
            f"# objective {best['value']:.6g} (default {s['default']['value']:.6g}); failed tuning runs: "
            f"{best['failed']}/{best['runs']}" + ("" if s["best_trial"] is not None else "; the default was best"),
            "# Paste into a scenario (compare --controllers NAME) or a suite ([benchmark.arm_compare.ARM.NAME]).", ""]
    return "\n".join(head) + to_toml({"compare": {t.name: s["table"]}})


def _write_csv(path: Path, rows: list[dict]) -> None:
    import csv
    import io

    keys: dict[str, None] = {}
    for r in rows:
        for k in r:
            keys.setdefault(k, None)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(keys))
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    outputs.write_atomic(path, buf.getvalue())


def one_line(s: dict) -> str:
    """The command's result in one line."""
    best = s["best"]
    if s["passed"]:
        which = (f"trial {s['best_trial']} of {s['trials']}" if s["best_trial"] is not None else
                 f"the default (none of {s['trials']} trials did better)")
        track = f", normalised tracking {best['tracking']:.4g}" if best.get("tracking") is not None else ""
        return (f"{s['name']}: {which} passes every tuning run ({best['runs']}){track}; objective "
                f"{s['default']['value']:.4g} (default) -> {best['value']:.4g}")
    return (f"{s['name']}: no gains in range pass every tuning run: the best fails {best['failed']}/{best['runs']} "
            f"({best['reason']})")


# ----------------------------------------------------------------------------------------- CLI
def add_parser(sub, parents) -> None:
    """The ``tune`` subcommand (blf_mujoco/cli.py)."""
    t = sub.add_parser("tune", parents=parents, help="search a controller's gains (optuna TPE) on a scenario's runs; "
                                                      "write a [compare.<name>_tuned] table")
    t.add_argument("scenario", help="scenario TOML file, or a shipped scenario by name")
    t.add_argument("--controller", required=True, help="a preset, a [compare.<name>] table or a controller kind "
                                                       "(as in compare --controllers)")
    t.add_argument("--trials", type=int, default=30, help="sets of gains tried (the budget; default 30), besides the default")
    t.add_argument("--seeds", type=int, default=3, help="tuning seeds per set of gains where the scenario draws "
                                                        f"anything (default 3; seeds {TUNING_SEED_BASE} on)")
    t.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    t.add_argument("--range", action="append", default=[], metavar="NAME=LOW:HIGH[:lin][:rel]",
                   help="search NAME in [LOW, HIGH] (log unless lin; a multiple of the base value with rel), "
                        "replacing or adding to the controller's declared ranges; repeatable")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key, repeatable")
    t.add_argument("--name", help="the tuned table's name (default <controller>_tuned)")
    t.add_argument("--out", help="output folder (default runs/tune/<scenario.name>-<name>)")
    t.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--yes", action="store_true", help="more runs than the batch limit, or more workers than cores")
    t.set_defaults(func=cmd_tune)


def cmd_tune(args) -> int:
    from blf_mujoco.tuning.space import parse_range

    outputs.refuse_empty_paths(args, str(args.scenario), "--out")
    try:
        ranges = dict(parse_range(r) for r in args.range)
    except ConfigValueError as exc:
        raise ScenarioError(str(args.scenario), exc.key, exc.message) from None
    try:
        tuner = Tuner(args.scenario, args.controller, args.trials, args.seeds, args.set, ranges, args.seed, args.name)
    except ConfigValueError as exc:
        raise ScenarioError(str(args.scenario), exc.key, exc.message) from None
    out = Path(args.out) if args.out else Path("runs") / "tune" / f"{tuner.scn.cfg.scenario.name}-{tuner.name}"
    s = tuner.run(out, args.workers, progress=not args.quiet, yes=args.yes)
    print(one_line(s))
    print(f"wrote {out / 'tuned.toml'}", file=sys.stderr if args.quiet else sys.stdout)
    return 0 if s["passed"] else 3
