"""Resumable studies: many independent fits, one JSON result file each, on one machine or a cluster.

A study is a list of [`Task`][] s. Each task names a worker function (``"module:function"``,
importable where it runs) and its keyword arguments, and owns one result file. A task whose
file holds a result is finished and never runs again, so a killed study picks up where it
stopped; a result file damaged afterwards (truncated, edited) is moved aside and computed again.

[`run_tasks`][] runs the rest on one of two backends, with the same result files:

* ``"processes"`` (default, embedded): spawned worker processes on this machine;
  ``processes=1`` runs the tasks in this process.
* ``"ray"``: Ray core tasks, on a private local Ray or a cluster (``address``).

Workers only compute; the driver writes every result and file (see
`task_execution`), atomically, first writer wins, so a study needs
no shared filesystem and a finished file is never rewritten. A task whose worker fails or dies
is retried up to ``max_retries`` times. Ctrl-C cancels the tasks in flight and says how to
resume.
"""

from __future__ import annotations

import logging
import os
import sys
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field

from torch_mapirl._arguments import check_int
from torch_mapirl._reading import read_json_file
from torch_mapirl.errors import ArgumentError, FileFormatError, TaskFailedError
from torch_mapirl.studies._backends import BACKENDS, WorkerDied
from torch_mapirl.studies._progress import StudyProgress
from torch_mapirl.studies._task_execution import land_outcome

__all__ = ["Task", "run_tasks", "read_results", "BACKENDS"]

_log = logging.getLogger(__name__)
_POLL_SECONDS = 1.0


@dataclass
class Task:
    """One fit of a study.

    Attributes:
        path: Its result file (JSON); existing means done.
        worker: ``"module:function"``; called as ``function(**arguments)`` and returning a
            JSON-serializable dict.
        arguments: Keyword arguments (JSON-serializable, so the task can cross processes).
        cost: A rough relative cost; the longest tasks start first, and the ETA weighs by it.
        files_argument: The worker's argument that receives a scratch folder for the files the
            task writes (``None``: it writes none). The files travel back with the result.
        files_to: The folder on the driver where those files land, at the same relative paths.
    """

    path: str
    worker: str
    arguments: dict = field(default_factory=dict)
    cost: float = 1.0
    files_argument: str | None = None
    files_to: str | None = None


def _check_tasks(tasks: list[Task]) -> None:
    if isinstance(tasks, Task):
        raise ArgumentError("tasks must be a list of Task; got one Task (pass [task])")
    if not isinstance(tasks, (list, tuple)) or not all(isinstance(task, Task) for task in tasks):
        kind = type(tasks).__name__ if not isinstance(tasks, (list, tuple)) else "a list holding other objects"
        raise ArgumentError(f"tasks must be a list of Task (e.g. from grid_tasks); got {kind}")
    for task in tasks:
        path = task.path
        if not isinstance(path, (str, os.PathLike)) or not os.fspath(path) or os.fspath(path).endswith(os.sep):
            raise ArgumentError(f"task path must name a result file (a non-empty path, not a folder); got {path!r}")
    paths = [task.path for task in tasks]
    if len(set(paths)) != len(paths):
        duplicate = next(p for p in paths if paths.count(p) > 1)
        raise ArgumentError(f"two tasks write the same result file {duplicate!r}")
    for task in tasks:
        module, colon, function = task.worker.partition(":") if isinstance(task.worker, str) else ("", "", "")
        if not (module and colon and function):
            raise ArgumentError(
                f"task {task.path!r}: worker {task.worker!r} must be 'module:function' "
                "(e.g. 'tests.studies._workers:square'), importable where the task runs"
            )
        if (task.files_argument is None) != (task.files_to is None):
            raise ArgumentError(f"task {task.path!r}: files_argument and files_to go together (one is None)")


def _finished(path: str) -> bool:
    """Whether ``path`` holds a finished result; a damaged one is moved aside, to be computed again.

    Results are written atomically, so a damaged file was truncated or edited afterwards; it is
    kept beside (``<name>.damaged``, numbered if taken) rather than deleted.
    """
    if not os.path.exists(path):
        return False
    try:
        result = read_json_file(path, "study result")
        if isinstance(result, dict):
            return True
        problem = f"study result file {path!r} holds a {type(result).__name__}, not a JSON object"
    except FileFormatError as error:
        problem = str(error)
    aside, number = f"{path}.damaged", 1
    while os.path.exists(aside):
        number += 1
        aside = f"{path}.damaged{number}"
    os.replace(path, aside)
    _log.warning("%s; moved it to %s and running its task again", problem, aside)
    return False


def _open_backend(backend: str, processes: int, address: str | None, num_cpus: int):
    if backend == "ray":
        from torch_mapirl.studies._backends.ray_cluster import RayBackend

        return RayBackend(address, num_cpus, local_cpus=processes)
    if address is not None:
        raise ArgumentError(f"address={address!r} needs backend='ray' (the processes backend runs on this machine)")
    if processes == 1:
        from torch_mapirl.studies._backends.inline import InlineBackend

        return InlineBackend()
    from torch_mapirl.studies._backends.processes import ProcessBackend

    return ProcessBackend(processes)


def _final_error(task: Task, error: BaseException, attempts: int) -> BaseException:
    if isinstance(error, WorkerDied):
        failure = TaskFailedError(f"task {task.path!r} failed on all {attempts} attempts; the last: {error}")
        failure.__cause__ = error
        return failure
    if hasattr(error, "add_note"):  # Python 3.11+
        error.add_note(f"study task {task.path!r} failed on all {attempts} attempts")
    return error


def run_tasks(
    tasks: list[Task],
    *,
    backend: str = "processes",
    processes: int = 1,
    address: str | None = None,
    num_cpus: int = 1,
    max_retries: int = 2,
    progress: bool | None = None,
    on_done: Callable[[str], None] | None = None,
) -> list[str]:
    """Run the unfinished tasks, longest first, and write each result as it arrives.

    Args:
        tasks: The study.
        backend: ``"processes"`` (this machine) or ``"ray"``.
        processes: Worker processes of the processes backend (1: run here, no pool); CPUs of
            the private local Ray when ``backend="ray"`` and ``address`` is ``None``.
        address: Ray address: ``None`` starts a private local Ray, ``"auto"`` joins the
            cluster ``ray start`` runs on this machine, ``"ray://host:port"`` a remote one.
        num_cpus: CPUs (and torch threads) per Ray task.
        max_retries: Further attempts of a task whose worker raised or died.
        progress: tqdm bar with an ETA; default only on a terminal.
        on_done: Called with each result path as it is written.

    Returns:
        The result paths written by this call (finished tasks are skipped).

    Raises:
        ArgumentError: A bad backend, count or address, or two tasks share a result file.
        TaskFailedError: A task's worker died on every attempt.
        Exception: A task's own error on its last attempt. Either is raised after the tasks in
            flight finish (their results are kept); queued tasks do not start.
        KeyboardInterrupt: Ctrl-C; the tasks in flight are cancelled first.
    """
    if backend not in BACKENDS:
        raise ArgumentError(f"backend must be one of {BACKENDS}, got {backend!r}")
    check_int(processes, "processes")
    check_int(num_cpus, "num_cpus")
    check_int(max_retries, "max_retries", minimum=0)
    _check_tasks(tasks)
    todo = deque(sorted((t for t in tasks if not _finished(t.path)), key=lambda t: -t.cost))
    if not todo:
        return []
    driver = _Driver(_open_backend(backend, processes, address, num_cpus), todo, max_retries, progress, on_done)
    return driver.run()


class _Driver:
    """The loop of [`run_tasks`][]: keep the backend full, retry failures, land results."""

    def __init__(self, runner, todo: deque, max_retries: int, progress: bool | None, on_done) -> None:
        self.runner, self.todo, self.max_retries, self.on_done = runner, todo, max_retries, on_done
        self.bar = StudyProgress([t.cost for t in todo], progress)
        self.in_flight: dict = {}
        self.attempts: Counter = Counter()
        self.written: list[str] = []
        self.error: BaseException | None = None
        self.parallel = 1

    def run(self) -> list[str]:
        try:
            while self.in_flight or (self.todo and self.error is None):
                # read once per round: on Ray each read asks the cluster for its CPUs
                limit, self.parallel = self.runner.in_flight_limit, self.runner.parallel
                while self.todo and self.error is None and len(self.in_flight) < limit:
                    task = self.todo.popleft()
                    self.in_flight[self.runner.submit(task)] = task
                for handle, outcome in self.runner.wait(list(self.in_flight), timeout=_POLL_SECONDS):
                    self._receive(self.in_flight.pop(handle), outcome)
        except KeyboardInterrupt:
            self.runner.cancel(list(self.in_flight))
            print(
                f"\ninterrupted: {len(self.written)} results written by this run are kept; the "
                f"{len(self.in_flight)} tasks in flight were cancelled. Run the same command again to resume: "
                "finished tasks are skipped.",
                file=sys.stderr,
            )
            raise
        finally:
            self.bar.close()
            self.runner.close()
        if self.error is not None:
            raise self.error
        return self.written

    def _receive(self, task: Task, outcome) -> None:
        if isinstance(outcome, BaseException):
            self.attempts[task.path] += 1
            if self.error is None and self.attempts[task.path] <= self.max_retries:
                name = type(outcome).__name__
                _log.warning(
                    "task %s failed on attempt %d (%s: %s); retrying",
                    task.path,
                    self.attempts[task.path],
                    name,
                    outcome,
                )
                self.todo.appendleft(task)
            elif self.error is None:  # the tasks in flight finish, queued ones do not start
                self.error = _final_error(task, outcome, self.attempts[task.path])
            return
        if land_outcome(task.path, outcome, task.files_to):
            self.written.append(task.path)
            if self.on_done is not None:
                self.on_done(task.path)
        self.bar.task_done(task.cost, outcome.seconds, self.parallel)


def read_results(paths: list[str]) -> dict[str, dict]:
    """The results that exist among ``paths`` (path → parsed JSON object); ``Task``s stand for their paths."""
    found = {}
    for path in paths:
        path = path.path if isinstance(path, Task) else path
        if not isinstance(path, (str, os.PathLike)):
            raise ArgumentError(f"read_results takes result paths (or Tasks); got {type(path).__name__}")
        if os.path.exists(path):
            try:
                result = read_json_file(path, "study result")
                if not isinstance(result, dict):
                    raise FileFormatError(
                        f"study result file {os.fspath(path)!r} holds a JSON {type(result).__name__}; a result "
                        "is a JSON object (the dict the worker returned)"
                    )
            except FileFormatError as error:
                raise FileFormatError(
                    f"{error}; delete it to have it computed again (run_tasks moves a damaged result aside itself)"
                ) from error
            found[path] = result
    return found
