"""Worker processes that end with their parent: nothing a killed driver started keeps computing.

``kill -9`` skips every clean-up, so a spawned worker cannot be told its parent is gone: it
would compute a fit or a chain nobody will collect. `init_worker` (a process pool's
initializer) starts a daemon thread that polls the parent's pid twice a second and ends the
worker when it changes. Both the study runner's process pool and parallel MCMC chains use it.
"""

from __future__ import annotations

import os
import threading
import time

__all__ = ["init_worker", "PARENT_POLL_SECONDS"]

#: How often a worker checks that its parent is still there.
PARENT_POLL_SECONDS = 0.5


def _exit_with_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_SECONDS)
    os._exit(1)  # the parent is gone: nobody will collect this result


def init_worker(parent: int) -> None:
    """Pool initializer: one torch thread, and an exit within half a second of the parent's death.

    Args:
        parent: The parent's pid, ``os.getpid()`` where the pool is made.
    """
    import torch

    # one BLAS/OpenMP thread per process: the parallelism is across processes
    torch.set_num_threads(1)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True, name="parent-watch").start()
