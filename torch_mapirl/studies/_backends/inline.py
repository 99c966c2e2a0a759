"""The embedded backend with one worker: tasks run in this process, one after the other.

No isolation: a task that kills its process kills the study (its finished results are kept).
It is the backend of ``processes=1``, where spawning a pool would only add start-up time.
"""

from __future__ import annotations

from torch_mapirl.studies._task_execution import execute_task

__all__ = ["InlineBackend"]


class InlineBackend:
    """Run each submitted task when it is waited for."""

    in_flight_limit = 1
    parallel = 1

    def __init__(self) -> None:
        self._queued: dict[int, tuple] = {}
        self._next = 0

    def submit(self, task) -> int:
        """Queue ``task``; returns its handle."""
        self._next += 1
        self._queued[self._next] = (task.worker, task.arguments, task.files_argument)
        return self._next

    def wait(self, handles: list, timeout: float) -> list[tuple]:
        """Run the first of ``handles``; returns ``[(handle, Outcome or exception)]``."""
        handle = handles[0]
        worker, arguments, files_argument = self._queued.pop(handle)
        try:
            return [(handle, execute_task(worker, arguments, files_argument))]
        except Exception as error:  # handed to the runner, which retries or raises it
            return [(handle, error)]

    def cancel(self, handles: list) -> None:
        """Drop queued tasks (nothing runs between calls)."""
        for handle in handles:
            self._queued.pop(handle, None)

    def close(self) -> None:
        """Nothing to release."""
