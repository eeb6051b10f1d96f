"""Errors that the command line reports as one line with exit code 2."""

from __future__ import annotations


class InputError(Exception):
    """Bad user input: a problem file, a plan file or a command-line value.

    ``str(error)`` is one line naming the file, the key path and what is wrong,
    e.g. ``problems/x.yaml: goals[0].tolerance: must be > 0, got -1``.
    """

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: " if source else ""
        what = f"{key}: " if key else ""
        super().__init__(f"{where}{what}{message}")

    def __reduce__(self):
        # Exception pickles only ``args`` (the joined line), which this __init__ does not
        # take; rebuild from the parts so the error survives a trip to a worker process
        # and back (subclasses included), with any extra attributes as state.
        return type(self), (self.source, self.key, self.message), self.__dict__


class ProblemError(InputError):
    """An invalid problem file or problem definition."""
