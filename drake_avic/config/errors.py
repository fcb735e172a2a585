"""The one error a scenario problem raises, naming its file and field path."""
from __future__ import annotations

__all__ = ["ScenarioError", "join_path"]


class ScenarioError(ValueError):
    """A scenario problem; ``str()`` is ``"{source}: {field}: {message}"``."""

    def __init__(self, source: str, field: str, message: str):
        self.source = str(source)
        self.field = str(field)
        self.message = " ".join(str(message).split())  # always one line
        super().__init__(f"{self.source}: {self.field}: {self.message}")

    def __reduce__(self):
        return (type(self), (self.source, self.field, self.message))


def join_path(path: str, key: str) -> str:
    """``plan`` + ``segments`` -> ``plan.segments`` (the field paths errors name)."""
    return key if not path else f"{path}.{key}"
