"""The kit's error types: one per kind of bad input, each naming what is wrong."""

from __future__ import annotations


class DgmapError(ValueError):
    """Base of every error the kit raises for bad input; the CLI prints it without a traceback."""


class TaskError(DgmapError):
    """A task (file or request) that cannot be used: names the file (if any) and the field."""

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None):
        self.path, self.field, self.message = path, field, message
        where = ": ".join(x for x in (path, f"field '{field}'" if field else None) if x)
        super().__init__(f"{where}: {message}" if where else message)
