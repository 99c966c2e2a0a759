"""A study driver run as a subprocess by the fault tests: ``python -m tests.studies._study_driver``.

Arguments: backend, folder, seconds of the slow tasks. Two quick tasks (values 0, 1) and two
slow ones (values 2, 3) of ``spin``, on 2 CPUs; the quick ones carry the higher cost hint, so
they start first and finish while the slow ones run.
"""

from __future__ import annotations

import os
import sys

from torch_mapirl.studies import Task, run_tasks


def tasks(folder: str, slow_seconds: float) -> list[Task]:
    """The study: PIDs in ``folder/pids``, one line per start in ``folder/starts.log``."""
    pid_dir = os.path.join(folder, "pids")
    os.makedirs(pid_dir, exist_ok=True)
    log = os.path.join(folder, "starts.log")
    out = []
    for value, seconds, cost in ((0, 0.0, 10.0), (1, 0.0, 10.0), (2, slow_seconds, 1.0), (3, slow_seconds, 1.0)):
        arguments = {"value": value, "seconds": seconds, "pid_dir": pid_dir, "log": log}
        path = os.path.join(folder, "results", f"{value}.json")
        out.append(Task(path, "tests.studies._workers:spin", arguments, cost))
    return out


if __name__ == "__main__":
    backend, folder, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    run_tasks(tasks(folder, seconds), backend=backend, processes=2, max_retries=0)
    print("study finished", flush=True)
