"""Where a study's tasks run: this process, a local process pool, or a Ray cluster.

Each backend is a thin adapter with the same four operations (``submit``, ``wait``, ``cancel``,
``close``), an ``in_flight_limit`` (tasks handed to it at once) and ``parallel`` (tasks it runs
at once). Retries, ordering, result files, progress
and interruption live once, in [`torch_mapirl.studies.run_tasks`][], so the backends
cannot drift apart in what a study produces.
"""

from __future__ import annotations

__all__ = ["WorkerDied", "BACKENDS"]

BACKENDS = ("processes", "ray")


class WorkerDied(RuntimeError):
    """The process running a task ended without returning (killed, out of memory, node lost)."""
