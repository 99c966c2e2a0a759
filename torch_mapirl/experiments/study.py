"""Resumable, parallel studies: many independent fits, one atomic JSON file each.

A study is a list of :class:`Task` s. Each task names a worker function (``"module:function"``,
importable in a fresh process) and its keyword arguments, and owns one result file. A task
whose file exists is finished and is never run again, so a killed study picks up where it
stopped and loses nothing that had finished: workers write their file atomically (temp file +
rename) the moment their fit ends, whatever happens to the parent or the other workers.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context

from torch_mapirl.arguments import check_int
from torch_mapirl.atomic import atomic_write_text
from torch_mapirl.errors import ArgumentError
from torch_mapirl.reading import read_json_file

__all__ = ["Task", "run_tasks", "read_results"]


@dataclass
class Task:
    """One fit of a study.

    Attributes:
        path: Its result file (JSON); existing means done.
        worker: ``"module:function"``; called as ``function(**arguments)`` and returning a
            JSON-serializable dict.
        arguments: Keyword arguments (JSON-serializable, so the task can cross processes).
        cost: A rough relative cost; the longest tasks start first.
    """

    path: str
    worker: str
    arguments: dict = field(default_factory=dict)
    cost: float = 1.0


def _execute(path: str, worker: str, arguments: dict) -> str:
    module, _, name = worker.partition(":")
    result = getattr(importlib.import_module(module), name)(**arguments)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=1, sort_keys=True) + "\n")
    return path


def _init_worker() -> None:
    import torch

    # one BLAS/OpenMP thread per process: the parallelism is across fits
    torch.set_num_threads(1)


def _progress_bar(total: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is an optional extra
        return None
    return tqdm(total=total, unit="fit")


def _check_unique_paths(tasks: list[Task]) -> None:
    """Raise :class:`ArgumentError` naming the first result file that two tasks share."""
    paths = [task.path for task in tasks]
    if len(set(paths)) != len(paths):
        duplicate = next(p for p in paths if paths.count(p) > 1)
        raise ArgumentError(f"two tasks write the same result file {duplicate!r}")


def _run_in_pool(todo: list[Task], processes: int, finished: Callable[[str], None]) -> None:
    """Run ``todo`` in a spawn pool, calling ``finished`` with each path written.

    On the first failure the queued tasks are cancelled, the running ones finish (their
    results are kept), and then the failure is raised.
    """
    with ProcessPoolExecutor(processes, mp_context=get_context("spawn"), initializer=_init_worker) as pool:
        pending = {pool.submit(_execute, t.path, t.worker, t.arguments) for t in todo}
        error = None
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                if future.exception() is not None:
                    if error is None:
                        error = future.exception()
                        for other in pending:  # stop queued tasks; running ones finish
                            other.cancel()
                else:
                    finished(future.result())
            pending = {f for f in pending if not f.cancelled()}
        if error is not None:
            raise error


def run_tasks(tasks: list[Task], *, processes: int = 1, progress: bool | None = None, on_done=None) -> list[str]:
    """Run the unfinished tasks, longest first, in ``processes`` worker processes.

    Args:
        tasks: The study.
        processes: Worker processes; 1 runs in this process (no pool).
        progress: tqdm bar; default only on a terminal.
        on_done (Callable[[str], None] | None): Called with each result path as it is written.

    Returns:
        The result paths written by this call (finished tasks are skipped).

    Raises:
        ArgumentError: ``processes < 1`` or two tasks share a result file.
        Exception: The first failing task's error (after the running tasks finish; their
            results are kept).
    """
    check_int(processes, "processes")
    _check_unique_paths(tasks)
    todo = sorted((t for t in tasks if not os.path.exists(t.path)), key=lambda t: -t.cost)
    bar = _progress_bar(len(todo), progress)
    written: list[str] = []

    def finished(path: str) -> None:
        written.append(path)
        if bar is not None:
            bar.update(1)
        if on_done is not None:
            on_done(path)

    try:
        if processes == 1:
            for task in todo:
                finished(_execute(task.path, task.worker, task.arguments))
            return written
        _run_in_pool(todo, processes, finished)
        return written
    finally:
        if bar is not None:
            bar.close()


def read_results(paths: list[str]) -> dict[str, dict]:
    """The results that exist among ``paths`` (path → parsed JSON)."""
    found = {}
    for path in paths:
        if os.path.exists(path):
            found[path] = read_json_file(path, "study result")
    return found
