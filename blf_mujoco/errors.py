"""Error types shared by the modules. Each one is reported by the CLI as one line, no traceback."""

from __future__ import annotations


class ScenarioError(Exception):
    """A scenario (file or ``--set`` override) is invalid.

    The message always names the source (file) and the dotted key, e.g.
    ``scenarios/x.toml: controller.k1: must be > 0 (got -1.0)``.
    """

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.message = message
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


class BarrierBreach(Exception):
    """An error left its barrier (|e_j,i| >= k_j,i): the BLF control law is undefined there."""

    def __init__(self, signal: str, joint: int, value: float, bound: float):
        self.signal = signal
        self.joint = joint
        self.value = value
        self.bound = bound
        super().__init__(f"|{signal}[{joint}]| = {abs(value):.6g} reached its barrier {bound:.6g}")


class ConfigValueError(ValueError):
    """A value that passed the schema but is inconsistent with the model or the rest of the scenario.

    Raised by builders (controllers, approximators) with the dotted key it concerns; the scenario
    loader turns it into a :class:`ScenarioError` that names the file.
    """

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}")
