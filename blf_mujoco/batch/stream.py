"""One sweep or benchmark run (or resumed) into its folder: the points prepared one at a time,
reused when their fingerprint is unchanged, run through an :class:`~blf_mujoco.batch.pool.Executor`,
and their rows written in the points' order to ``results.csv``."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from blf_mujoco import outputs
from blf_mujoco.batch.points import _metrics_ok, _sha, fingerprint, read_json, run_point, stale_reason
from blf_mujoco.errors import ScenarioError

if TYPE_CHECKING:
    from blf_mujoco.batch.pool import Executor

# ------------------------------------------------------------------------------- the batch
@dataclass
class Prepared:
    """A point ready to run (or already decided): its row label, its folder key, what to run."""

    index: int
    label: dict[str, Any]
    key: str  # the folder name under runs/
    toml: str | None = None  # the resolved scenario (None: invalid here)
    source: str = ""
    fingerprint: dict | None = None
    error: str | None = None  # invalid for its values, found in this process
    status: str = "invalid"


@dataclass
class Counts:
    points: int = 0  # points taken from the stream
    distinct: int = 0  # rows (repeated identical points make one)
    resumed: int = 0  # results reused
    ran: int = 0  # points run now
    stale: int = 0  # stored results not reused (another fingerprint, or corrupt)
    stale_reasons: dict[str, int] = field(default_factory=dict)


class Batch:
    """One sweep or benchmark run (or resumed) into ``out``.

    ``make_row(prepared, result) -> dict`` builds a results row from a point's label and its
    result (``{"status", "metrics"}`` or ``{"status", "error"}``); ``on_row(row)`` sees each row as
    it is decided, in the points' order."""

    def __init__(self, out: Path, kind: str, name: str, source: str, make_row: Callable[[Prepared, dict], dict],
                 keep_timeseries: bool = False, label_in_key: bool = False):
        self.out = Path(out)
        self.kind, self.name, self.source = kind, name, source
        self.make_row = make_row
        self.keep_timeseries = keep_timeseries
        self.label_in_key = label_in_key
        self.counts = Counts()
        from blf_mujoco.plugins import loaded_plugins

        self.plugins = tuple(loaded_plugins())

    # -- preparing
    def prepare(self, index: int, label: dict, scn_or_error, source: str) -> Prepared:
        """A point from its loaded scenario (or the ScenarioError it raised when loaded): resolved
        here, keyed and fingerprinted."""
        from blf_mujoco import scenario

        lab = json.dumps(label, sort_keys=True, default=str) if self.label_in_key else ""
        if isinstance(scn_or_error, ScenarioError):
            exc = scn_or_error
            return Prepared(index, label, _sha((lab + "\n" + source + exc.message).encode())[:16],
                            error=f"{exc.key}: {exc.message}" if exc.key else exc.message, status=exc.status)
        try:
            res = scenario.resolve(scn_or_error)
        except ScenarioError as exc:
            return Prepared(index, label, _sha((lab + "\n" + source + exc.message).encode())[:16],
                            error=f"{exc.key}: {exc.message}" if exc.key else exc.message, status=exc.status)
        d = res.to_dict()
        text = scenario.to_toml(d)
        fp = fingerprint(text, d, self.plugins)
        key = _sha((lab + "\n" + text).encode())[:16]
        return Prepared(index, label, key, toml=text, source=source, fingerprint=fp)

    # -- resuming
    def stored(self, p: Prepared) -> dict | None:
        """The stored result of a point if it can be reused (the same fingerprint), else None."""
        run_dir = self.out / "runs" / p.key
        params = read_json(run_dir / "params.json")
        if params is None:
            return None
        old = params.get("fingerprint") if isinstance(params, dict) else None
        if not isinstance(old, dict) or old.get("key") != p.fingerprint["key"]:
            self._stale(stale_reason(old, p.fingerprint))
            return None
        if (run_dir / "metrics.json").exists():
            m = read_json(run_dir / "metrics.json")
            if _metrics_ok(m):
                return {"status": m["status"], "metrics": m}
            self._stale("metrics.json corrupt")
            return None
        err = read_json(run_dir / "error.json")
        if isinstance(err, dict) and err.get("status") in ("invalid", "outside_domain") and "error" in err:
            return {"status": err["status"], "error": err["error"]}
        return None  # not finished, or failed (a worker died): run it

    def _stale(self, reason: str) -> None:
        self.counts.stale += 1
        self.counts.stale_reasons[reason] = self.counts.stale_reasons.get(reason, 0) + 1

    # -- running
    def run(self, points: Iterator[Prepared], executor: Executor, on_row: Callable[[dict], None]) -> Path:
        """Run or resume every point; rows to ``results.csv`` (whole, at the end) and ``on_row``."""
        rows_path = self.out / "results.csv"
        order = _InOrder(on_row)
        with outputs.atomic_path(self.out / ".rows.jsonl") as tmp_rows:
            with open(tmp_rows, "w", encoding="utf-8") as sink:
                def emit(row: dict) -> None:
                    sink.write(json.dumps(row, default=str) + "\n")
                    order.on_row(row)

                order.emit = emit
                executor.run(self._todo(points, order), self, order)
            _jsonl_to_csv(tmp_rows, rows_path)
        return rows_path

    def _todo(self, points: Iterator[Prepared], order: _InOrder) -> Iterator[tuple[Prepared, Path, dict]]:
        """The points to run; the others (invalid, resumed, repeated) decided on the way."""
        seen: set[str] = set()
        for p in points:
            self.counts.points += 1
            if p.key in seen:  # the same resolved scenario twice (a repeated grid value): one row
                order.skip(p.index)
                continue
            seen.add(p.key)
            self.counts.distinct += 1
            if p.toml is None:
                order.put(p.index, self.make_row(p, {"status": p.status, "error": p.error}))
                continue
            old = self.stored(p)
            if old is not None:
                self.counts.resumed += 1
                order.put(p.index, self.make_row(p, old))
                continue
            self.counts.ran += 1
            params = {"label": p.label, "fingerprint": p.fingerprint, "blf_mujoco": _version()}
            yield p, self.out / "runs" / p.key, params

    def submit(self, ex, item):
        p, run_dir, params = item
        return ex.submit(run_point, str(run_dir), p.toml, p.source, params, self.keep_timeseries, self.plugins)

    def failed(self, item, reason: str, detail: str | None = None) -> dict:
        p, run_dir, _ = item
        error = {"status": "failed", "error": reason}
        if detail:
            error["detail"] = detail
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            outputs.write_json(run_dir / "error.json", error)
        except outputs.OutputError:
            raise
        except OSError as exc:
            raise outputs.output_error(run_dir, exc) from None
        return self.make_row(p, {"status": "failed", "error": reason})


def _version() -> str:
    from blf_mujoco import __version__

    return __version__


class _InOrder:
    """Rows arrive in any order; they leave (``emit``) in the points' order."""

    def __init__(self, on_row: Callable[[dict], None]):
        self.on_row = on_row
        self.emit: Callable[[dict], None] = on_row
        self.next = 0
        self.waiting: dict[int, dict | None] = {}

    def put(self, index: int, row: dict | None) -> None:
        self.waiting[index] = row
        while self.next in self.waiting:
            r = self.waiting.pop(self.next)
            if r is not None:
                self.emit(r)
            self.next += 1

    def skip(self, index: int) -> None:
        self.put(index, None)


def _jsonl_to_csv(src: Path, dst: Path) -> None:
    """The rows (one JSON object a line) as a CSV whose columns are every key, in first-seen order:
    two passes over the file, one row in memory at a time."""
    keys: dict[str, None] = {}
    with open(src, encoding="utf-8") as fh:
        for line in fh:
            for k in json.loads(line):
                keys.setdefault(k, None)
    with outputs.atomic_path(dst) as tmp, open(tmp, "w", newline="", encoding="utf-8") as out, \
            open(src, encoding="utf-8") as fh:
        w = csv.DictWriter(out, fieldnames=list(keys))
        w.writeheader()
        for line in fh:
            w.writerow({k: ("" if v is None else v) for k, v in json.loads(line).items()})


def read_rows(path: Path) -> Iterator[dict]:
    """The rows of a results.csv (strings as written; empty cells are None)."""
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            yield {k: (None if v == "" else v) for k, v in r.items()}
