"""TOML in and out: scenario and sweep files read strictly (size, encoding, nesting, integers too
long, each failure one :class:`~blf_mujoco.errors.ScenarioError` naming the file and key), and a
small writer of resolved tables (:func:`to_toml`)."""

from __future__ import annotations

import math
import re
import sys
import tomllib
from pathlib import Path
from typing import Any

from blf_mujoco.errors import ScenarioError
from blf_mujoco.schema import TOO_DEEP

#: Largest scenario or sweep file that is read (bytes); scenario files are a few kB.
MAX_FILE_BYTES = 4 * 2**20


def _int_too_long() -> str:
    return (f"integer too long (more than {sys.get_int_max_str_digits()} digits; integers must satisfy "
            f"abs(n) <= 2**63 - 1)")


def _is_int_limit(exc: ValueError) -> bool:
    """tomllib's int() hit the interpreter's limit on digits (sys.get_int_max_str_digits)."""
    return not isinstance(exc, tomllib.TOMLDecodeError) and "integer string conversion" in str(exc)


def _huge_int_key(text: str) -> str:
    """The dotted key of the first integer of ``text`` too long for ``int()``: each run of too many
    digits is replaced by a short out-of-range integer until the text parses, then
    the key holding that integer is named (the file is never converted whole). "" if not found."""
    limit = sys.get_int_max_str_digits()
    for _ in range(100):
        m = re.search(r"[0-9][0-9_]{%d,}" % limit, text)
        if m is None:
            return ""
        text = text[:m.start()] + "99999999999999999999" + text[m.end():]
        try:
            table = tomllib.loads(text)
        except (ValueError, RecursionError):
            continue
        stack: list[tuple[Any, str]] = [(table, "")]
        while stack:
            v, k = stack.pop()
            if isinstance(v, dict):
                stack.extend(reversed([(x, f"{k}.{n}" if k else n) for n, x in v.items()]))
            elif isinstance(v, list):
                stack.extend(reversed([(x, f"{k}[{i}]") for i, x in enumerate(v)]))
            elif isinstance(v, int) and v == 99999999999999999999:
                return k
        return ""
    return ""


def parse_toml(text: str, source: str) -> dict:
    """Parse TOML text; every failure is one :class:`ScenarioError` naming ``source`` (and the key of
    an integer too long to convert)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"invalid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses once per level of nested arrays and inline tables
        raise ScenarioError(source, "", TOO_DEEP) from None
    except ValueError as exc:
        if not _is_int_limit(exc):
            raise ScenarioError(source, "", f"invalid TOML: {exc}") from None
        key = _huge_int_key(text)
        raise ScenarioError(source, key, _int_too_long()) from None


def read_toml(path: str | Path, source: str) -> dict:
    """Read and parse a TOML file (a scenario or a sweep file) strictly: a file that cannot be read,
    is larger than :data:`MAX_FILE_BYTES`, is not UTF-8 (e.g. binary), is not TOML or nests too
    deeply is one :class:`ScenarioError` naming ``source``. A UTF-8 byte-order mark at the start is
    skipped (as Python's "utf-8-sig" does). The values are not checked here
    (:func:`blf_mujoco.schema.validate_table` does that, with the keys)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(source, "", f"larger than {MAX_FILE_BYTES // 2**20} MiB: not a scenario "
                                        f"or sweep file")
    data = data.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark (some editors write one), as "utf-8-sig"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(source, "", f"not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}): "
                                        f"a TOML file must be UTF-8; is it a binary file?") from None
    return parse_toml(text, source)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(table: dict) -> str:
    """Write nested dicts of scalars and lists as TOML (tables after plain keys, None dropped)."""
    lines: list[str] = []

    def emit(prefix: str, node: dict) -> None:
        plain = {k: v for k, v in node.items() if not isinstance(v, dict) and v is not None}
        subs = {k: v for k, v in node.items() if isinstance(v, dict)}
        if prefix and (plain or not subs):
            lines.append(f"[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{k} = {_toml_value(v)}")
        if prefix and plain:
            lines.append("")
        for k, v in subs.items():
            emit(f"{prefix}.{k}" if prefix else k, v)

    emit("", table)
    return "\n".join(lines).rstrip() + "\n"


#: The comment line of a resolved scenario that names the plugins it was run with.
NEEDS = "# needs: "


def needs_line(specs: list[str] | tuple[str, ...]) -> str:
    """``# needs: --plugin A --allow-import B`` (and a newline) for a resolved scenario written by a
    process that loaded these plugin specs (:func:`blf_mujoco.plugins.loaded_plugins`); "" if none.
    A plugin file is named by its absolute path, so that the line works from any folder."""
    import shlex

    words = []
    for spec in specs:
        if spec.startswith("--allow-import="):
            words.append(f"--allow-import {shlex.quote(spec.split('=', 1)[1])}")
        elif spec.lower().endswith(".py") or "/" in spec or "\\" in spec:
            words.append(f"--plugin {shlex.quote(str(Path(spec).expanduser().resolve()))}")
        else:
            words.append(f"--plugin {shlex.quote(spec)}")
    return f"{NEEDS}{' '.join(words)}\n" if words else ""


def read_needs(path: str | Path) -> str:
    """The plugins a resolved scenario file says it needs (the text after ``# needs: `` in its
    leading comment lines), or ""."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for _ in range(8):
                line = fh.readline()
                if not line.startswith("#"):
                    break
                if line.startswith(NEEDS):
                    return line[len(NEEDS):].strip()
    except OSError:
        pass
    return ""
