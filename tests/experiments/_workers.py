"""Worker functions for the study-runner tests (importable from spawned processes)."""

from __future__ import annotations

import os


def square(value: int, fail_on: int | None = None, marker: str | None = None) -> dict:
    """Return ``value²``; raise for ``fail_on``; append to ``marker`` to count executions."""
    if marker is not None:
        with open(marker, "a") as handle:
            handle.write(f"{value}\n")
    if value == fail_on:
        raise RuntimeError(f"task {value} was interrupted")
    return {"value": value, "square": value * value, "pid": os.getpid()}
