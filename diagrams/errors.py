"""Errors raised by diagrams: what is wrong, by block and port name."""


class DiagramError(ValueError):
    """A diagram that cannot be compiled as given; the message names the ports at fault."""


class SimulationError(RuntimeError):
    """A run that failed part-way; ``result`` holds what was computed up to the failure."""

    def __init__(self, message: str, result):
        super().__init__(message)
        self.result = result


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; ``result`` holds what was computed before it."""

    def __init__(self, result):
        super().__init__("run interrupted")
        self.result = result


class CacheWarning(UserWarning):
    """The compiled-code cache was unusable (not writable, or an entry was broken) and was worked around."""
