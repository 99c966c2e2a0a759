"""What runs on a worker for one study task, and how its outcome lands on the driver.

A worker never writes into the study's folders: it computes, and returns the result together
with any files the task produced (TensorBoard runs, posterior draws) in an [`Outcome`][].
The driver writes them. A study therefore needs no filesystem shared between the driver and
its workers, which is what a cluster without shared storage gives you, and a worker that
outlives a killed driver has nowhere to write.

On the driver, files land before the result: the result file is the mark of a finished task, so
it must be the last thing written. A manifest beside the result lists the files of the attempt
in progress; a rerun of a task that never got its result removes them first, so TensorBoard
never shows two copies of a fit.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass, field

from torch_mapirl._atomic import atomic_create_text, atomic_write, atomic_write_text

__all__ = ["Outcome", "execute_task", "land_outcome", "result_text"]


@dataclass
class Outcome:
    """A finished task as it travels back to the driver.

    Attributes:
        result: The worker function's JSON-serializable dict.
        files: Files the task wrote under its scratch folder, relative path → bytes.
        seconds: Wall time of the worker function.
        host: Where it ran (``hostname:pid``), for the record.
    """

    result: dict
    files: dict[str, bytes] = field(default_factory=dict)
    seconds: float = 0.0
    host: str = ""


def _collect_files(root: str) -> dict[str, bytes]:
    files = {}
    for folder, _, names in os.walk(root):
        for name in names:
            path = os.path.join(folder, name)
            with open(path, "rb") as handle:
                files[os.path.relpath(path, root)] = handle.read()
    return files


def execute_task(
    worker: str, arguments: dict, files_argument: str | None = None, threads: int | None = None
) -> Outcome:
    """Run ``worker(**arguments)`` here and pack what it returned and wrote.

    Args:
        worker: ``"module:function"``.
        arguments: Its keyword arguments.
        files_argument: The argument that receives a fresh scratch folder for the task's files
            (``None``: the task writes none).
        threads: ``torch.set_num_threads`` for this task (``None``: leave it).

    Returns:
        The [`Outcome`][].
    """
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    module, _, name = worker.partition(":")
    function = getattr(importlib.import_module(module), name)
    scratch = tempfile.mkdtemp(prefix="torch_mapirl-task-") if files_argument else None
    try:
        if scratch is not None:
            arguments = {**arguments, files_argument: scratch}
        start = time.perf_counter()
        result = function(**arguments)
        seconds = time.perf_counter() - start
        files = _collect_files(scratch) if scratch is not None else {}
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return Outcome(result, files, seconds, f"{socket.gethostname()}:{os.getpid()}")


def result_text(result: dict) -> str:
    """The result file's text: the same bytes whichever backend computed it."""
    return json.dumps(result, indent=1, sort_keys=True) + "\n"


def _manifest_path(result_path: str) -> str:
    folder, name = os.path.split(result_path)
    return os.path.join(folder, f".{name}.files")


def _remove_earlier_attempt(result_path: str) -> None:
    manifest = _manifest_path(result_path)
    if not os.path.exists(manifest):
        return
    with open(manifest) as handle:
        for line in handle.read().splitlines():
            if line and os.path.exists(line):
                os.unlink(line)
    os.unlink(manifest)


def land_outcome(result_path: str, outcome: Outcome, files_to: str | None) -> bool:
    """Write a task's files, then its result, on the driver.

    The first writer wins: an existing result file is never rewritten (and then its files are
    not touched either).

    Args:
        result_path: The task's result file.
        outcome: What the worker returned.
        files_to: Folder that receives ``outcome.files`` (required when there are any).

    Returns:
        Whether this call wrote the result (``False``: it existed already).
    """
    if os.path.exists(result_path):
        return False
    os.makedirs(os.path.dirname(result_path) or ".", exist_ok=True)
    _remove_earlier_attempt(result_path)
    if outcome.files:
        targets = {os.path.join(files_to, relative): data for relative, data in outcome.files.items()}
        atomic_write_text(_manifest_path(result_path), "".join(f"{path}\n" for path in targets))
        for path, data in targets.items():
            atomic_write(path, lambda stream, data=data: stream.write(data))
    written = atomic_create_text(result_path, result_text(outcome.result))
    if os.path.exists(_manifest_path(result_path)):
        os.unlink(_manifest_path(result_path))
    return written
