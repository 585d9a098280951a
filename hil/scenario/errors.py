"""One error type for every bad scenario file, printed as one line naming file and field."""

from __future__ import annotations

from hil.errors import UserError


class ScenarioError(ValueError, UserError):
    """A scenario file that cannot be run: ``file: field: reason``."""

    def __init__(self, path: str, field: str, reason: str) -> None:
        self.path, self.field, self.reason = path, field, reason
        where = f"{path}: {field}" if field else path
        super().__init__(f"{where}: {reason}")
