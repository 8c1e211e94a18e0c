"""Errors that name the file and what is wrong with it."""

from __future__ import annotations

import os

__all__ = ["CaptureError"]


class CaptureError(ValueError):
    """A capture file or folder that cannot be used.

    ``CaptureError(path, problem)``; ``str(e) == f"{path}: {problem}"``, one line
    that names the file and what is wrong. Attributes ``path`` and ``problem``.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str) -> None:
        super().__init__(path, problem)
        self.path = path
        self.problem = problem

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"
