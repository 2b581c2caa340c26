"""Exceptions shared by the command line and the sub-commands' modules (no module imports ``cli``)."""

__all__ = ["RunError", "UsageError"]


class UsageError(ValueError):
    """A bad argument: reported on one line, exit status 2."""


class RunError(RuntimeError):
    """A co-simulation stopped: an FMU failed, or a value could not be passed on. One line, exit status 1."""
