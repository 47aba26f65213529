"""Error types shared by the modules. Each one is reported by the CLI as one line, no traceback."""

from __future__ import annotations

#: Characters that would break a one-line message: C0/C1 controls, DEL and the line separators that
#: ``str.splitlines`` splits on.
_BREAKS = {0x7F, 0x85, 0x2028, 0x2029}


def printable(text: str) -> str:
    """``text`` as one printable line: control characters and line breaks escaped as in ``repr``,
    and the lone surrogates that undecodable command-line bytes arrive as (``surrogateescape``)
    shown as the bytes they stand for (``\\xff``). Idempotent; any stream can write the result."""
    out = []
    for ch in text:
        o = ord(ch)
        if 0xDC80 <= o <= 0xDCFF:
            out.append(f"\\x{o - 0xDC00:02x}")
        elif 0xD800 <= o <= 0xDFFF:
            out.append(f"\\u{o:04x}")
        elif o < 0x20 or 0x80 <= o < 0xA0 or o in _BREAKS:
            out.append(repr(ch)[1:-1])
        else:
            out.append(ch)
    return "".join(out)


def describe_exception(exc: BaseException) -> str:
    """``Type: message`` of an exception from the user's code, on one line (the message's first
    non-empty line), for the one-line reports of plugin failures."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return printable(f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__)


class ScenarioError(Exception):
    """A scenario (file or ``--set`` override) is invalid.

    The message always names the source (file) and the dotted key, e.g.
    ``scenarios/x.toml: controller.k1: must be > 0 (got -1.0)``, and is always one printable line
    (:func:`printable`), whatever bytes the file or the command line held.
    """

    #: The status of a batch point refused with this error (blf_mujoco/batch/).
    status = "invalid"

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.message = message
        text = f"{source}: {key}: {message}" if key else f"{source}: {message}"
        super().__init__(printable(text))

    def __reduce__(self):  # picklable across processes (a sweep worker's error)
        return (type(self), (self.source, self.key, self.message))


class OutsideDomain(ScenarioError):
    """The controller's law is undefined at the run's initial state (say the BLF's initial errors
    outside its barriers): in a batch that draw is recorded as ``outside_domain`` for that
    controller, never redrawn for it (the draws are the same for every controller)."""

    status = "outside_domain"


class BarrierBreach(Exception):
    """An error left its barrier (|e_j,i| >= k_j,i): the BLF control law is undefined there."""

    def __init__(self, signal: str, joint: int, value: float, bound: float, name: str = ""):
        self.signal = signal
        self.joint = joint  # index, 0-based
        self.value = value
        self.bound = bound
        self.name = name  # the arm's joint name (the model's), "" if unknown
        at = f" (joint {name})" if name else ""
        super().__init__(f"|{signal}[{joint}]| = {abs(value):.6g} reached its barrier {bound:.6g}{at}")


class ConfigValueError(ValueError):
    """A value that passed the schema but is inconsistent with the model or the rest of the scenario.

    Raised by builders (controllers, approximators) with the dotted key it concerns; the scenario
    loader turns it into a :class:`ScenarioError` that names the file.
    """

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}")
