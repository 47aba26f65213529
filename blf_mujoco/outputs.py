"""Everything this tool writes, written whole or not at all, and never over a user's file.

Three kinds of output, one rule each (docs/outputs.md lists the guarantees and their tests):

- **A folder written whole** (a run, a compare, a generated figures folder): :class:`RunFolder`. It is
  filled in a hidden staging folder beside its place (the time series stream there,
  :class:`blf_mujoco.recording.DiskSink`) and swapped into place at the end (:meth:`RunFolder.commit`),
  with a manifest (:data:`MANIFEST`) that names every file it holds. A reader therefore sees the
  previous folder or this one, whole, never a mixture. An existing folder is replaced only if it is
  empty or if everything in it is named by its manifest: a folder that holds anything else (a user's
  note beside a run's files, a subfolder, a dotfile, a run folder of an older version without a
  manifest) is refused before anything runs, naming the first foreign entry. The current folder, the
  folders above it and the home folder are never replaced.
- **A folder written into** (a sweep, a benchmark): :func:`claim_folder`. Its manifest says which
  tool made it (kind and name); it may be used if it is new, empty, or carries the manifest of the
  same kind and name (a resume). Nothing in it that the tool did not write is ever touched.
- **A file** (``check --json``, ``benchmark --docs``, a generated docs page, a video outside its run
  folder): :func:`check_output_file` before the work, :func:`write_atomic` after. An existing file
  is replaced only if it is this tool's output of that kind (a marker in its content:
  :func:`is_generated`), never one of the command's inputs.

Every file goes through one writer, :func:`write_atomic` (or :func:`atomic_path` for a library that
writes a path itself): a temporary file beside it, flushed to disk, renamed over it; removed if
anything fails. A full disk (ENOSPC, EFBIG, EDQUOT) anywhere is an :class:`OutputError`: one line
naming the path (exit 2), no partial file kept, the previous outputs whole.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
import sys
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path

from blf_mujoco.errors import ScenarioError

_SPECIAL = ("/proc", "/sys", "/dev")

#: The manifest of a folder this tool made: ``{"tool", "kind", "name", "version", "files"}``.
MANIFEST = ".blf-mujoco.json"
TOOL = "blf-mujoco"

#: errno values that mean "the disk cannot take it": one line naming the path, exit 2.
DISK_FULL = {errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", errno.ENOSPC)}


class OutputError(ScenarioError):
    """An output cannot be written (a full disk, a file-system error): one line naming the path."""

    def __init__(self, path: Path | str, message: str):
        super().__init__(str(path), "", message)

    def __reduce__(self):
        return (type(self), (self.source, self.message))


def _why(exc: OSError) -> str:
    if exc.errno in DISK_FULL:
        return f"the disk is full ({os.strerror(exc.errno)}): nothing partial was kept"
    return exc.strerror or str(exc)


def output_error(path: Path | str, exc: OSError) -> OutputError:
    """The :class:`OutputError` of an OSError met while writing ``path``."""
    return OutputError(path, f"cannot write: {_why(exc)}")


# ------------------------------------------------------------------------------------- files
def _temp_beside(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:12]}")


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temporary path beside ``path`` for a library that writes a file by name (numpy, zipfile,
    matplotlib); renamed over ``path`` when the block ends without an exception, removed otherwise.
    An OSError becomes an :class:`OutputError` naming ``path``."""
    path = Path(path)
    tmp = _temp_beside(path)
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise output_error(path, exc) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_atomic(path: Path | str, data: str | bytes) -> Path:
    """Write ``data`` (text is UTF-8) to ``path`` whole: a temporary file beside it, flushed and
    renamed over it. The one writer of every file this tool writes."""
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(raw)
        fh.flush()
    return path


def write_json(path: Path | str, obj) -> Path:
    return write_atomic(path, json.dumps(obj, indent=2) + "\n")


#: write_text_atomic: the name of the earlier API (text only).
write_text_atomic = write_atomic


# ------------------------------------------------------------------------------------- paths
def _is_system(absolute: Path) -> bool:
    return any(absolute == Path(s) or Path(s) in absolute.parents for s in _SPECIAL)


def _check_name(path: Path, what: str, source: str) -> None:
    """A name the file system can hold (ENAMETOOLONG), before any call that would meet it."""
    if not str(path):
        raise ScenarioError(source, what, "is empty: give a path")
    parts = Path(path).parts
    for i, part in enumerate(parts):
        room = 255 - (32 if i == len(parts) - 1 else 0)  # NAME_MAX; the last also names a temporary beside it
        if len(os.fsencode(part)) > room:
            raise ScenarioError(source, what, f"a name in the path is {len(os.fsencode(part))} bytes long "
                                              f"({part[:16]}...): at most {room} here")
    if len(os.fsencode(os.path.abspath(path))) > 4000:  # PATH_MAX 4096, less room for what goes inside
        raise ScenarioError(source, what, f"the path is {len(os.fsencode(os.path.abspath(path)))} bytes long: at most 4000")


def _writable_parent(path: Path, absolute: Path, what: str, source: str) -> None:
    parent = absolute.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ScenarioError(source, what, f"cannot write to {path}: {parent} is not a writable folder")


def _protected(absolute: Path) -> bool:
    """The current folder, a folder above it, the home folder or the root: never replaced or claimed."""
    cwd, home = Path(os.path.realpath(os.getcwd())), Path(os.path.realpath(Path.home()))
    return absolute in (cwd, home, Path("/")) or absolute in cwd.parents


def check_output_path(path: Path, what: str, source: str, folder: bool, replaces: bool = False) -> Path:
    """Refuse, before any work, an output path that cannot be written (one line naming it). With
    ``replaces`` (a folder replaced whole: :class:`RunFolder`), also one that holds anything this
    tool did not write (:func:`foreign_entry`), and the current folder, those above it and home.
    A symbolic link is followed."""
    path = Path(path)
    _check_name(path, what, source)
    if os.path.islink(path) and not path.exists():
        raise ScenarioError(source, what, f"{path} is a symbolic link to nothing ({os.readlink(path)})")
    absolute = Path(os.path.realpath(path))
    if _is_system(absolute):
        raise ScenarioError(source, what, f"cannot write to {path}: a system folder")
    if folder and path.exists() and not path.is_dir():
        raise ScenarioError(source, what, f"{path} exists and is not a folder")
    if not folder and path.is_dir():
        raise ScenarioError(source, what, f"{path} is a folder, not a file")
    if folder and replaces:
        if _protected(absolute):
            raise ScenarioError(source, what, f"{path} is the current folder, a folder above it or the home "
                                              f"folder: a run replaces its folder whole; give a folder of its own")
        if absolute.is_dir():
            foreign = foreign_entry(absolute)
            if foreign is not None:
                how = ("which this tool did not write" if read_manifest(absolute) is not None else
                       f"and is not a folder this tool wrote (it has no {MANIFEST})")
                raise ScenarioError(source, what, f"{path} holds {foreign!r} {how}: a run replaces its folder "
                                                  f"whole and never removes your files; give a new or empty folder "
                                                  f"(or remove it yourself)")
    _writable_parent(path, absolute, what, source)
    if not folder and path.exists() and not os.access(path, os.W_OK):
        raise ScenarioError(source, what, f"cannot write to {path}: not writable")
    return path


# ------------------------------------------------------------------------------------- manifests
def read_manifest(folder: Path) -> dict | None:
    """The manifest of ``folder`` if it has a valid one of this tool, else None."""
    p = Path(folder) / MANIFEST
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(m, dict) or m.get("tool") != TOOL or not isinstance(m.get("files", []), list):
        return None
    return m


def _entries(folder: Path) -> Iterator[str]:
    """Every entry below ``folder`` (files, links, folders), relative, sorted, depth first."""
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        rel = os.path.relpath(root, folder)
        for name in sorted(files + [d for d in dirs if os.path.islink(os.path.join(root, d))]):
            yield name if rel == "." else f"{rel}/{name}"
        for d in dirs:
            if not os.path.islink(os.path.join(root, d)):
                yield (d if rel == "." else f"{rel}/{d}") + "/"


def foreign_entry(folder: Path, kinds: Iterable[str] | None = None) -> str | None:
    """The first entry of ``folder`` that its manifest does not name (all of them without a valid
    manifest, or with one of another kind), or None: the folder is empty or entirely this tool's."""
    m = read_manifest(folder)
    if m is not None and kinds is not None and m.get("kind") not in set(kinds):
        m = None
    owned = set(m["files"]) if m is not None else set()
    dirs = {"/".join(Path(f).parts[:i]) + "/" for f in owned for i in range(1, len(Path(f).parts))}
    for e in _entries(Path(folder)):
        if e == MANIFEST and m is not None:
            continue
        if e.endswith("/") and e in dirs:
            continue
        if e not in owned:
            return e.rstrip("/")
    return None


def manifest(kind: str, name: str, files: list[str]) -> dict:
    from blf_mujoco import __version__

    return {"tool": TOOL, "kind": kind, "name": name, "version": __version__, "files": sorted(files)}


def _files_below(folder: Path) -> list[str]:
    return [e for e in _entries(folder) if not e.endswith("/") and e != MANIFEST]


# ------------------------------------------------------------------------------------- run folder
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(parent: Path, name: str) -> None:
    """Staging and replaced folders of runs into ``name`` whose process has died (killed midway)."""
    for p in parent.glob(f".{name}.*-*-*"):
        kind, _, rest = p.name[len(name) + 2:].partition("-")
        pid = rest.split("-", 1)[0]
        if kind in ("tmp", "old") and pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    rc = renameat2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE)
    return rc == 0


class RunFolder:
    """A folder written whole: checked at construction, staged, committed (with its manifest) or
    aborted.

    ``kind`` names what it holds ("run", "compare", "figures"): a folder of this tool of another
    kind is refused too. The staging folder is ``.<name>.tmp-<pid>-<random>`` beside the folder;
    ones left by a process that died (SIGKILL) are removed by the next run into the same folder."""

    def __init__(self, out: Path, source: str = "", what: str = "--out", kind: str = "run"):
        checked = check_output_path(Path(out), what, source, folder=True, replaces=True)
        self.kind = kind
        self.out = checked
        self.target = Path(os.path.realpath(checked))  # a symbolic link: its target
        self.source, self.what = source, what
        self._check_kind()
        parent = self.target.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            _remove_stale(parent, self.target.name)
            self.staging = parent / f".{self.target.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:12]}"
            self.staging.mkdir()
        except OSError as exc:
            raise ScenarioError(source, what, f"cannot write to {self.out}: {_why(exc)}") from None

    def _check_kind(self) -> None:
        m = read_manifest(self.target) if self.target.is_dir() else None
        if m is not None and m.get("kind") != self.kind:
            raise ScenarioError(self.source, self.what, f"{self.out} holds the outputs of a {m.get('kind')!r}, "
                                                        f"not of a {self.kind!r}: give another folder")

    def commit(self) -> Path:
        """Write the manifest, then put the staged outputs in place of the folder (replacing an
        earlier output of this tool): an atomic swap where the system has one, so a reader always
        finds a whole folder. The folder is checked again just before (a file put there meanwhile
        is never removed)."""
        write_json(self.staging / MANIFEST, manifest(self.kind, self.target.name, _files_below(self.staging)))
        target = self.target
        while True:
            if target.is_dir():
                foreign = foreign_entry(target)
                if foreign is not None:
                    raise ScenarioError(self.source, self.what, f"{self.out} now holds {foreign!r}, which this tool "
                                                                f"did not write: nothing replaced")
            try:
                os.rename(self.staging, target)  # atomic; fails if target is a non-empty folder
                return self.out
            except OSError:
                if not target.exists():
                    raise
            if _exchange(self.staging, target):  # the old outputs are now at the staging path
                shutil.rmtree(self.staging, ignore_errors=True)
                return self.out
            trash = target.parent / f".{target.name}.old-{os.getpid()}-{uuid.uuid4().hex[:12]}"
            try:
                os.rename(target, trash)
            except FileNotFoundError:  # another run moved it first
                continue
            shutil.rmtree(trash, ignore_errors=True)

    def abort(self) -> None:
        shutil.rmtree(self.staging, ignore_errors=True)

    @contextlib.contextmanager
    def writing(self) -> Iterator[Path]:
        """``with folder.writing() as staging:`` fill ``staging``; committed when the block ends,
        aborted (nothing of it kept) if it raises. A write error (a full disk) is one
        :class:`OutputError` naming the folder the user gave."""
        try:
            yield self.staging
            self.commit()
        except OutputError as exc:
            self.abort()
            raise OutputError(self.out, exc.message) from None
        except OSError as exc:
            self.abort()
            raise output_error(self.out, exc) from None
        except BaseException:
            self.abort()
            raise


# ------------------------------------------------------------------------------------- claimed folder
#: Top-level names a sweep or benchmark folder of an earlier version (no manifest) holds: such a
#: folder, with its ``.lock``, is adopted.
_LEGACY_BATCH = {".lock", "results.csv", "summary.json", "summary.md", "cells.csv", "benchmark.md", "runs"}


def claim_folder(out: Path, kind: str, name: str, source: str, what: str = "--out") -> Path:
    """Make ``out`` the folder of the sweep or benchmark ``name`` (``kind``: "sweep" or
    "benchmark"), or refuse it with one line: it may be new, empty, or this tool's folder of the
    same kind and name (a resume); never the current folder, one above it, or home."""
    out = Path(out)
    check_output_path(out, what, source, folder=True)
    absolute = Path(os.path.realpath(out))
    if _protected(absolute):
        raise ScenarioError(source, what, f"{out} is the current folder, a folder above it or the home folder: "
                                          f"give the {kind} a folder of its own")
    m = read_manifest(absolute) if absolute.is_dir() else None
    if m is not None:
        if m.get("kind") != kind or m.get("name") != name:
            raise ScenarioError(source, what, f"{out} holds the outputs of the {m.get('kind')} {m.get('name')!r}, "
                                              f"not of the {kind} {name!r}: give another folder")
        return out
    if absolute.is_dir():
        entries = sorted(p.name for p in absolute.iterdir())
        legacy = entries and ".lock" in entries and all(
            e in _LEGACY_BATCH or (e.startswith("sweep_") and e.endswith(".png")) for e in entries)
        if entries and not legacy:
            raise ScenarioError(source, what, f"{out} holds {entries[0]!r}, which this tool did not write: give "
                                              f"the {kind} a new or empty folder")
    try:
        absolute.mkdir(parents=True, exist_ok=True)
        write_json(absolute / MANIFEST, manifest(kind, name, []))
    except OSError as exc:
        raise output_error(out, exc) from None
    return out


# ------------------------------------------------------------------------------------- single files
#: What marks a file as this tool's output, by kind: a JSON key, or a text in a Markdown page's head.
_MD_MARKERS = ("<!-- generated by blf-mujoco", "(source: `blf_mujoco/", "do not edit by hand")


def generated_marker(kind: str) -> str:
    """The first line of a generated Markdown page of ``kind`` (e.g. "benchmark")."""
    return f"<!-- generated by blf-mujoco {kind}; do not edit by hand -->"


def is_generated(path: Path, kind: str) -> bool:
    """True if ``path`` holds this tool's output of ``kind``: JSON with ``"generator"`` naming it,
    a Markdown page with a generator's mark in its first lines, an MP4 with its comment."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            obj = json.loads(path.read_text(encoding="utf-8"))
            return isinstance(obj, dict) and obj.get("generator") == f"{TOOL} {kind}"
        if suffix == ".mp4":
            return _mp4_comment(path).startswith(f"{TOOL} {kind}")
        with open(path, encoding="utf-8") as fh:
            head = "".join(fh.readline() for _ in range(6))
    except (OSError, ValueError):
        return False
    return any(m in head for m in _MD_MARKERS)


def _mp4_comment(path: Path) -> str:
    try:
        import av

        with av.open(str(path)) as c:
            return str(c.metadata.get("comment", ""))
    except Exception:  # noqa: BLE001 - not a readable MP4: not ours
        return ""


def check_output_file(path: Path, what: str, source: str, kind: str, inputs: Iterable[Path | str] = ()) -> Path:
    """Refuse, before any work, a file output that would overwrite one of the command's ``inputs``
    or an existing file that is not this tool's output of ``kind`` (:func:`is_generated`)."""
    path = check_output_path(Path(path), what, source, folder=False)
    real = os.path.realpath(path)
    for i in inputs:
        if i is not None and os.path.exists(i) and os.path.realpath(i) == real:
            raise ScenarioError(source, what, f"{path} is an input of this command: it is never overwritten")
    if path.exists() and not is_generated(path, kind):
        raise ScenarioError(source, what, f"{path} exists and is not an output of blf-mujoco {kind}: it is "
                                          f"never overwritten; give a new file name (or remove it yourself)")
    return path


def refuse_empty_paths(args, source: str, *flags: str) -> None:
    """An output path given as "" would silently mean the default (or no video): refuse it, one line
    naming the flag (``--out``, ``--json``, ``--video``, ``--docs``), before anything runs."""
    for flag in flags:
        if getattr(args, flag.lstrip("-").replace("-", "_"), None) == "":
            raise ScenarioError(source, flag, "is empty: give a path, or leave the option out for its default")
