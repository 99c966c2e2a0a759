"""The embedded backend: a pool of spawned worker processes on this machine (no server).

Built on Pebble's process pool rather than `ProcessPoolExecutor`,
because a worker that dies there breaks the whole pool and fails every running task, while
Pebble fails only the dead worker's task and starts a replacement: exactly what a retry needs.

Every worker watches its parent: when the driver is gone (``kill -9`` skips every clean-up),
the worker exits within half a second instead of computing fits nobody will collect.
"""

from __future__ import annotations

import os
from concurrent.futures import FIRST_COMPLETED, wait
from multiprocessing import get_context

from torch_mapirl._optional import require
from torch_mapirl._parent_watch import init_worker
from torch_mapirl.studies._backends import WorkerDied
from torch_mapirl.studies._task_execution import execute_task

__all__ = ["ProcessBackend"]


class ProcessBackend:
    """A Pebble pool of ``processes`` spawned workers, one thread each."""

    def __init__(self, processes: int) -> None:
        pebble = require("pebble", "studies", "the processes backend")

        # exactly as many as run: none waits in Pebble's queue, so all in flight are running
        self.in_flight_limit = processes
        self.parallel = processes
        self._expired = pebble.ProcessExpired
        self._pool = pebble.ProcessPool(
            max_workers=processes, initializer=init_worker, initargs=(os.getpid(),), context=get_context("spawn")
        )

    def submit(self, task):
        """Schedule ``task`` on the pool; returns its future."""
        return self._pool.schedule(execute_task, args=(task.worker, task.arguments, task.files_argument))

    def wait(self, handles: list, timeout: float) -> list[tuple]:
        """The futures among ``handles`` that finish within ``timeout`` seconds, with outcomes."""
        done, _ = wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        out = []
        for future in done:
            error = future.exception()
            if isinstance(error, self._expired):
                error = WorkerDied(f"worker process {error.pid} died with exit code {error.exitcode}")
            out.append((future, error if error is not None else future.result()))
        return out

    def cancel(self, handles: list) -> None:
        """Cancel ``handles``; Pebble stops a running task by ending its worker."""
        for future in handles:
            future.cancel()

    def close(self) -> None:
        """Stop the workers and wait for them."""
        self._pool.stop()
        self._pool.join()
