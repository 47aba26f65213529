"""The ``blf-mujoco`` command.

    blf-mujoco run SCENARIO [--out DIR] [--set dotted.key=value ...] [--quiet]
                   [--video FILE.mp4] [--fps FPS] [--size WxH] [--yes]
    blf-mujoco compare SCENARIO [--controllers a,b,...] [--out DIR] [--set ...] [--quiet] [--no-series] [--yes]
    blf-mujoco check SCENARIO [--set ...] [--epsilon E] [--samples N] [--json FILE]
    blf-mujoco reproduce [--docs DIR]
    blf-mujoco list

Every command takes ``--plugin MODULE`` (import your code first) and ``--allow-import MODULE``
(let a scenario import that module by naming ``kind = "MODULE:factory"``); a scenario alone
imports nothing (docs/extending.md).

Exit codes: 0 run ok; 2 invalid input (one line on stderr naming file and key, nothing
written; also an output that cannot be written, a full disk included, and a ``--plugin`` that
fails to import, SystemExit included, and a SystemExit from a plugin's code anywhere but
``compute``); 3 a constraint was violated (the realised q or q' left the box: status "violated")
or the controller broke down (its law undefined, a barrier reached: status "breakdown"); 4 the
simulation diverged; 5 MuJoCo rejected the commanded torque (non-finite or beyond 1e10 N m); 6 the
controller raised in ``compute`` (status "error": a plugin's failure, named in the stop reason).
Runs that end 3, 4, 5 or 6 still write all their outputs. A commanded torque beyond tau_d is
saturation (the motor clamps it): reported, not a failure. ``compare`` and ``check`` exit 0
whatever the runs or the verdict (2 for invalid input); ``run`` prints check's one-line verdict
first (not with --quiet).
``run`` and ``compare`` print the planned control steps and an estimated wall time on stderr
before runs estimated to take more than a minute (not with --quiet), and refuse (exit 2) runs
estimated to take more than an hour unless ``--yes`` is given (docs/scenarios.md#run-time).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from blf_mujoco.errors import ScenarioError
from blf_mujoco.outputs import refuse_empty_paths

#: What ``blf-mujoco --help`` says first: what the tool is and what it does, in one paragraph.
DESCRIPTION = (
    "A MuJoCo testbed for the constrained adaptive neural-network controller of Wang, Sun, Pan & Yu "
    "(ISNN 2017): a barrier-Lyapunov backstepping law that keeps a robot arm's joint positions, "
    "velocities and torques inside their bounds while a neural network learns the arm's unknown "
    "dynamics. A scenario (a TOML file, or a shipped one by name: `blf-mujoco list`) names the arm, "
    "the reference, the constraints and the controller; `run` simulates it and writes its metrics, "
    "time series and plots, `compare` runs several controllers on it like with like, `check` says "
    "whether the paper's conditions hold, `sweep` and `benchmark` run many, and `init` writes a "
    "starter scenario for your own arm."
)

_SUMMARY_ROWS = [
    ("rms_e1", "rms e1 (rad)"),
    ("rms_e1_settled", "rms e1, t > settle (rad)"),
    ("max_abs_e1", "max |e1| (rad)"),
    ("max_abs_e2", "max |e2| (rad/s)"),
    ("max_abs_e3", "max |e3| (N m)"),
    ("max_abs_q", "max |q| (rad)"),
    ("max_abs_qd", "max |q'| (rad/s)"),
    ("max_abs_tau", "max |tau| commanded (N m)"),
    ("saturated_fraction", "saturated fraction"),
    ("rms_f_tilde_settled", "rms f - f_hat, settled (rad/s^2)"),
    ("nmse_f_settled", "nmse of f_hat, settled"),
]


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_table(m: dict, joint_names: list[str]) -> str:
    """A plain-text table of the headline metrics, one column per joint."""
    cols = joint_names
    rows = []
    for key, label in _SUMMARY_ROWS:
        if key in m and m[key] is not None:
            rows.append([label] + [_fmt(v) for v in m[key]])
    groups = (("violations", "violations (steps)"), ("min_margin", "min margin"),
              ("barrier_violations", "barrier reached (steps)"), ("barrier_min_margin", "barrier margin"))
    for group, label in groups:
        for c, vals in (m.get(group) or {}).items():
            rows.append([f"{label} {c}"] + ([_fmt(v) for v in vals] if vals is not None else ["-"] * len(cols)))
    rows.append(["commands beyond tau_d (steps)"] + [_fmt(v) for v in m["saturation_steps"]])
    width0 = max(len(r[0]) for r in rows)
    widths = [max(len(c), *(len(r[i + 1]) for r in rows)) for i, c in enumerate(cols)]
    lines = ["  ".join([" " * width0] + [c.rjust(w) for c, w in zip(cols, widths)])]
    for r in rows:
        lines.append("  ".join([r[0].ljust(width0)] + [v.rjust(w) for v, w in zip(r[1:], widths)]))
    return "\n".join(lines)


def _progress_bar(total: int, label: str):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=label, unit="step", delay=2.0, mininterval=0.5, leave=False,
               file=sys.stderr, disable=None)
    last = [0]

    def update(k: int) -> None:
        bar.update(k - last[0])
        last[0] = k

    return bar, update


def _plan(args, source: str, label: str, runs: list) -> None:
    """Before the first run: the planned control steps and the estimated wall time on stderr when
    the estimate passes a minute (not with --quiet); beyond an hour, refused unless --yes
    (blf_mujoco.runner.MAX_ESTIMATED_WALL_S). ``runs``: (resolved scenario, engine) per run."""
    from blf_mujoco import runner

    steps = sum(res.steps for res, _ in runs)
    wall = sum(runner.estimate_wall_s(res, engine) for res, engine in runs)
    engines = "/".join(sorted({engine for _, engine in runs}))
    what = (f"{steps} control steps ({runs[0][0].cfg.sim.t_end:.6g} s simulated, {engines} engine)" if len(runs) == 1
            else f"{len(runs)} runs, {steps} control steps in all ({engines} engines)")
    if wall > runner.MAX_ESTIMATED_WALL_S and not args.yes:
        raise ScenarioError(source, "sim.t_end", f"{what} would take up to an estimated {runner.duration(wall)} of "
                                                 f"wall time, more than the {runner.duration(runner.MAX_ESTIMATED_WALL_S)} "
                                                 f"allowed without --yes: shorten the run, or pass --yes")
    if wall > runner.ANNOUNCE_WALL_S and not args.quiet:
        print(f"{label}: {what}: estimated wall time up to {runner.duration(wall)}", file=sys.stderr)


def _source(args) -> str:
    from blf_mujoco.errors import printable
    from blf_mujoco.scenario import locate

    return printable(str(locate(args.scenario)))


def cmd_run(args) -> int:
    from blf_mujoco import outputs, runner, scenario

    refuse_empty_paths(args, _source(args), "--out", "--video")
    scn = scenario.load(args.scenario, args.set + _video_overrides(args))
    res = scenario.resolve(scn)
    out = Path(args.out) if args.out else Path("runs") / res.cfg.scenario.name
    outputs.check_output_path(out, "--out", scn.source, folder=True, replaces=True)  # before anything runs
    if res.cfg.video.enabled and Path(res.cfg.video.file).is_absolute():  # outside the run folder
        outputs.check_output_file(Path(res.cfg.video.file), "--video", scn.source, "video", inputs=[scn.path])
    setup = runner.build(res)
    _plan(args, scn.source, res.cfg.scenario.name, [(res, runner.engine_for(setup))])
    if not args.quiet:
        from blf_mujoco import feasibility

        report = feasibility.check(scn)
        if report.applicable:
            print(report.one_line())
    recorders = []

    def observers(folder):
        if not res.cfg.video.enabled:  # set up (backend, encoder) before the run: errors are one line
            return ()
        from blf_mujoco import video

        recorders.append(video.recorder_for(setup, folder, log=lambda msg: print(msg, file=sys.stderr)))
        return tuple(recorders)

    bar, update = _progress_bar(res.steps, res.cfg.scenario.name)
    try:
        result = runner.execute(setup, out, update, observers)
    finally:
        bar.close()
    m = result.metrics
    if not args.quiet:
        why = m["stop_reason"] or m.get("breakdown_reason")
        print(f"{res.cfg.scenario.name}: {m['status']}"
              + (f" ({why})" if why else "")
              + f"; {m['t_end']:.3f} s simulated in {m['wall_time_s']:.2f} s "
                f"({m['realtime_factor']:.1f}x real time), {m['steps']} control steps")
        print(summary_table(m, res.joint_names))
        print(f"output: {out}")
        for recorder in recorders:
            print(f"video: {recorder.describe()}")
    return runner.EXIT_CODES[m["status"]]


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit():
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 960x540, got {text!r}")
    return int(w), int(h)


def _video_overrides(args) -> list[str]:
    """``--video/--fps/--size`` as ``[video]`` overrides, validated with the scenario's schema."""
    out = []
    if getattr(args, "video", None):
        out += ["video.enabled=true", f"video.file={json.dumps(str(Path(args.video).resolve()))}"]
    if getattr(args, "fps", None) is not None:
        out.append(f"video.fps={args.fps!r}")
    if getattr(args, "size", None) is not None:
        out += [f"video.width={args.size[0]}", f"video.height={args.size[1]}"]
    return out


def cmd_compare(args) -> int:
    from blf_mujoco import compare

    refuse_empty_paths(args, _source(args), "--out")
    scn = compare.load(args.scenario, args.set)  # one horizon for every entry, then your --set
    names = [c.strip() for c in args.controllers.split(",")] if args.controllers else compare.DEFAULT_CONTROLLERS
    out = Path(args.out) if args.out else Path("runs") / scn.cfg.scenario.name / "compare"
    command = "blf-mujoco compare " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["compare"] else "blf-mujoco compare"
    log = (lambda name: None) if args.quiet else (lambda name: print(f"running {name}", file=sys.stderr))
    plan = lambda ents: _plan(args, scn.source, "compare", [(e.res, e.engine) for e in ents])  # noqa: E731
    results, _ = compare.run(scn, names, out, command, progress=log, series=not args.no_series, before_runs=plan)
    if not args.quiet:
        print((out / "compare.md").read_text().split("## Plots")[0].rstrip())
        print(f"output: {out}")
    return 0


def cmd_check(args) -> int:
    from blf_mujoco import feasibility, metrics, outputs, scenario

    refuse_empty_paths(args, _source(args), "--json")
    scn = scenario.load(args.scenario, args.set)
    if args.json:  # never the scenario itself, nor a file that is not a check report
        outputs.check_output_file(Path(args.json), "--json", scn.source, "check", inputs=[scn.path])
    report = feasibility.check(scn, epsilon=args.epsilon, samples=args.samples)
    print(report.text())
    if args.json:
        outputs.write_json(Path(args.json), {"generator": f"{outputs.TOOL} check",
                                             **metrics.jsonable(report.to_dict())})
    return 0


def cmd_reproduce(args) -> int:
    from blf_mujoco import reproduce

    refuse_empty_paths(args, "reproduce", "--docs")
    names = args.pages.split(",")
    for name in names:  # every name checked before any page is written
        if name not in reproduce.PAGES:
            raise ScenarioError("--pages", name, f"unknown page; known: {', '.join(reproduce.PAGES)}")
    from blf_mujoco import outputs

    docs = outputs.check_output_path(Path(args.docs), "--docs", "reproduce", folder=True)
    for name in names:  # and every page it would write: never over a file that is not one of them
        outputs.check_output_file(docs / reproduce.PAGE_FILES[name], "--docs", "reproduce", "reproduce")
    docs.mkdir(parents=True, exist_ok=True)
    for name in names:
        print(f"wrote {reproduce.PAGES[name](docs)}")
    return 0


def cmd_sweep(args) -> int:
    from blf_mujoco import sweep

    refuse_empty_paths(args, str(args.sweep), "--out")
    out = Path(args.out) if args.out is not None else None
    summary = sweep.run_sweep(args.sweep, out, executor=args.executor, workers=args.workers,
                              address=args.address, progress=not args.quiet, yes=args.yes)
    if not args.quiet:
        print(sweep.summary_markdown(summary))
        print(f"output: {out or Path('runs') / 'sweeps' / summary['name']}")
    return 0


def cmd_init(args) -> int:
    from blf_mujoco import starter
    from blf_mujoco.errors import ConfigValueError

    summary = None
    try:
        joints = [j.strip() for j in args.joints.split(",")] if args.joints else None
        out = Path(args.out) if args.out is not None else None
        if out is not None and out.exists():
            raise ScenarioError("init", "--out", f"{args.out} exists: init does not overwrite a scenario")
        folder = out.parent if out is not None else None
        if args.tune is not None:
            if args.tune < 1:
                raise ConfigValueError("--tune", f"must be at least 1 trial, got {args.tune}")
            study = Path(args.tune_out) if args.tune_out else Path("runs") / "tune" / f"init-{Path(args.model).stem}"
            text, summary = starter.tuned_starter(args.model, joints, folder, args.tune, study, args.workers,
                                                  progress=out is not None)
        else:
            text = starter.starter(args.model, joints, folder=folder)
        if out is None:
            print(text)
        else:
            from blf_mujoco import outputs

            outputs.write_atomic(out, text)
    except ConfigValueError as exc:
        raise ScenarioError("init", exc.key, exc.message) from None
    if summary is not None:
        from blf_mujoco.tuning import one_line

        print(one_line(summary), file=sys.stderr)
        return 0 if summary["passed"] else 3
    return 0


def cmd_list(args) -> int:
    from blf_mujoco import plugins
    from blf_mujoco.registry import registries
    from blf_mujoco.scenario import shipped_scenarios

    plugins.load_entry_points()
    for label, reg in registries().items():  # models, controllers, approximators, references, presets
        entries = reg.origins()
        print(f"{label + ':':15s}" + ", ".join(k for k, o in entries.items() if o == "built in"))
        for kind, origin in entries.items():
            if origin != "built in":
                print(f"{'':15s}{kind}  [{origin}]")
    shipped = shipped_scenarios()
    print(f"{'scenarios:':15s}" + ", ".join(s for s in shipped if not s.startswith("sweeps/")))
    print(f"{'sweeps:':15s}" + ", ".join(s for s in shipped if s.startswith("sweeps/")))
    return 0


def _number(low: float, integer: bool = False):
    """An argparse type: a number >= low (integer if asked), or a one-line usage error."""

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if integer else 'a number'}, "
                                             f"got {text!r}") from None
        if not value >= low:  # also NaN
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="blf-mujoco", description=DESCRIPTION,
                                epilog="Exit codes: 0 ok; 2 invalid input; 3 a constraint violated or a breakdown; 4 diverged; "
                                       "5 MuJoCo rejected the torque; 6 the controller raised. Every key: docs/scenarios.md.")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                        help="import MODULE (a module name or a .py file) first: its controllers, "
                             "approximators, references and models (docs/extending.md); repeatable")
    common.add_argument("--allow-import", action="append", default=[], metavar="MODULE",
                        help="let a scenario import MODULE (a dotted module name) by naming "
                             "kind = \"MODULE:factory\"; without it a scenario names only modules already "
                             "loaded by --plugin or an entry point (docs/extending.md); repeatable")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", parents=[common], help="run one scenario and write metrics, time series and plots")
    r.add_argument("scenario", help="scenario TOML file, or a shipped scenario by name (blf-mujoco list)")
    r.add_argument("--out", help="output folder (default runs/<scenario.name>)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (dotted path; value read as TOML), repeatable")
    r.add_argument("--quiet", action="store_true", help="print nothing on success")
    r.add_argument("--video", metavar="FILE.mp4",
                   help="render the run offscreen into this MP4 (H.264); same as [video] enabled/file")
    r.add_argument("--fps", type=float, help="video frames per simulated second (default 30)")
    r.add_argument("--size", type=_size, metavar="WxH", help="video frame size in pixels (default 960x540)")
    r.add_argument("--yes", action="store_true", help="run even if the run is estimated to take more than an hour")
    r.set_defaults(func=cmd_run)
    c = sub.add_parser("compare", parents=[common], help="run several controllers on one scenario; write a table and overlay plots")
    c.add_argument("scenario", help="scenario TOML file")
    c.add_argument("--controllers", metavar="A,B,...",
                   help="presets, [compare.<name>] tables or registered controller kinds (default: blf_lwnn,"
                        "blf_rbf,blf_none,pd,pd_gravity,ctc_oracle; see docs/compare.md)")
    c.add_argument("--out", help="output folder (default runs/<scenario.name>/compare)")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key for every entry (as in run), repeatable")
    c.add_argument("--quiet", action="store_true", help="print nothing on success")
    c.add_argument("--no-series", action="store_true", help="no timeseries.npz per entry (metrics and scenario only)")
    c.add_argument("--yes", action="store_true", help="run even if the runs are estimated to take more than an hour")
    c.set_defaults(func=cmd_compare)
    k = sub.add_parser("check", parents=[common], help="evaluate the theorem's feasibility condition (35) for a scenario")
    k.add_argument("scenario", help="scenario TOML file")
    k.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (as in run), repeatable")
    k.add_argument("--epsilon", type=_number(0.0), default=None,
                   help="bound on the NN's local approximation error (26) for reading (b); default 0 "
                        "(sup abs(f) of the nominal model when f_hat = 0)")
    k.add_argument("--samples", type=_number(1, integer=True), default=4000,
                   help="random samples for the maxima (default 4000)")
    k.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    k.set_defaults(func=cmd_check)
    g = sub.add_parser("reproduce", parents=[common], help="rerun the scenarios behind the generated docs pages and rewrite them")
    g.add_argument("--docs", default="docs", help="docs folder (default docs)")
    g.add_argument("--pages", default="reproduction,arms,models,robustness",
                   help="comma-separated: reproduction (one-link, sect. 4), arms (2-7 DOF), models, robustness")
    g.set_defaults(func=cmd_reproduce)
    w = sub.add_parser("sweep", parents=[common], help="run a sweep (grid or random sampling over scenario keys)")
    w.add_argument("sweep", help="sweep TOML file (docs/sweeps.md)")
    w.add_argument("--out", help="output folder (default runs/sweeps/<sweep.name>)")
    w.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local process pool (default) or a Dask cluster")
    w.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    w.add_argument("--address", help="Dask scheduler address, e.g. tcp://10.0.0.1:8786")
    w.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    w.add_argument("--yes", action="store_true", help="run more than 100,000 points, or more workers than cores")
    w.set_defaults(func=cmd_sweep)
    from blf_mujoco import benchmark

    benchmark.add_parser(sub, [common])
    from blf_mujoco import tuning

    tuning.add_parser(sub, [common])
    i = sub.add_parser("init", parents=[common], help="print a commented starter scenario for an arm "
                                                      "(limits, home pose, reference, gains scaled to it)")
    i.add_argument("model", help="a registered model (blf-mujoco list), or an arm file (.xml MJCF, .urdf)")
    i.add_argument("--joints", metavar="A,B,...", help="an arm file's actuated chain, base to tip (default: every "
                                                       "hinge/slide joint; the others are removed)")
    i.add_argument("--out", metavar="FILE.toml", help="write the scenario here (refused if it exists) instead of "
                                                      "printing it; the arm file's path is written relative to "
                                                      "FILE's folder (printed: relative to the current directory)")
    i.add_argument("--tune", type=int, metavar="N", help="then tune the BLF gains (lambda1-3, k3) with blf-mujoco tune: "
                                                       "N trials on the starter's own run (exit 3 if no gains in range "
                                                       "keep every constraint: the reason in one line)")
    i.add_argument("--tune-out", metavar="DIR", help="the tuning study's folder (default runs/tune/init-<model>)")
    i.add_argument("--workers", type=int, help="with --tune: local worker processes (default: all cores)")
    i.set_defaults(func=cmd_init)
    ls = sub.add_parser("list", parents=[common], help="list registered models, controllers, approximators, scenarios")
    ls.set_defaults(func=cmd_list)
    return p


def _mujoco_import_error() -> str | None:
    """MuJoCo loads the OpenGL backend that MUJOCO_GL names when it is imported: a broken one (e.g.
    MUJOCO_GL=osmesa without libOSMesa) fails every command, so say so in one line."""
    try:
        import mujoco  # noqa: F401
    except Exception as exc:  # noqa: BLE001
        gl = os.environ.get("MUJOCO_GL")
        why = (str(exc).strip().splitlines() or [""])[-1]
        return ("cannot import mujoco" + (f" with MUJOCO_GL={gl} (unset it or choose egl/osmesa)" if gl else "")
                + f": {type(exc).__name__}: {why}")
    return None


def _cwd_for_plugin(spec: str) -> None:
    """``--plugin NAME`` finds a module NAME in the current directory too: when no installed module
    has that name, the current directory is appended to ``sys.path`` (after every other entry, so
    it never shadows an installed module; sweep and benchmark workers inherit it). Only for
    ``--plugin``: without one the current directory is not on the path."""
    import importlib.util

    from blf_mujoco import plugins

    if spec.startswith("--") or plugins.module_name_problem(spec) is not None:
        return  # a file path (loaded as a file) or not a module name (the import reports it)
    cwd = os.getcwd()
    if any(os.path.abspath(p or os.curdir) == cwd for p in sys.path):
        return
    try:
        found = importlib.util.find_spec(spec.split(".")[0])
    except (ImportError, ValueError):
        found = None
    if found is None and (os.path.isfile(os.path.join(cwd, spec.split(".")[0] + ".py"))
                          or os.path.isdir(os.path.join(cwd, spec.split(".")[0]))):
        sys.path.append(cwd)


def _load_plugins(specs: list[str], allowed: list[str]) -> None:
    from blf_mujoco import plugins

    for name in allowed:  # checked first: nothing imported for a bad command line
        problem = plugins.module_name_problem(name)
        if problem:
            raise ScenarioError(f"--allow-import {name}", "", problem)
    for spec in specs:
        _cwd_for_plugin(spec)
        try:
            plugins.load_plugin(spec)
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - the user's module: one line, whatever it raised
            from blf_mujoco.errors import describe_exception

            raise ScenarioError(f"--plugin {spec}", "", f"cannot import: {describe_exception(exc)}") from None
    for name in allowed:
        plugins.allow_import(name)


def _sigterm(signum, frame):  # SIGTERM is handled as Ctrl-C: outputs are aborted, not left half written
    raise KeyboardInterrupt


def _show_mujoco_warnings(quiet: bool) -> logging.Handler | None:
    """MuJoCo's own warnings (the ``mujoco`` logger, blf_mujoco/arms/) on stderr, one a line,
    unless --quiet; a run counts them in metrics["mujoco_warnings"] either way."""
    if quiet:
        return None
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    logging.getLogger("mujoco").addHandler(handler)
    return handler


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm)
    failed = _mujoco_import_error()
    if failed:
        print(f"error: {failed}", file=sys.stderr)
        return 2
    shown = _show_mujoco_warnings(getattr(args, "quiet", False))
    try:
        _load_plugins(args.plugin, args.allow_import)
        return args.func(args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a write that no output path of ours wrapped (a library's own file)
        from blf_mujoco.outputs import DISK_FULL, output_error

        if exc.errno not in DISK_FULL:
            raise
        print(f"error: {output_error(exc.filename or '(an output file)', exc)}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # no command of ours exits so: the user's code did (a plugin's reference, ...)
        print(f"error: SystemExit({exc.code!r}) raised by a plugin while the command ran: stopped "
              f"(a run's outputs are not written)", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. ``blf-mujoco check ... | head``: the reader left
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no flush error at exit
        except OSError:
            pass
        return 0
    finally:
        if shown is not None:
            logging.getLogger("mujoco").removeHandler(shown)


if __name__ == "__main__":
    sys.exit(main())
