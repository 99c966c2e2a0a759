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


def _first_attempt(marker: str) -> bool:
    """True exactly once per marker file: on the attempt that creates it."""
    try:
        with open(marker, "x"):
            return True
    except FileExistsError:
        return False


def flaky(value: int, marker: str) -> dict:
    """Raise on the first attempt, succeed on the next."""
    if _first_attempt(marker):
        raise RuntimeError(f"injected failure of task {value}")
    return {"value": value, "square": value * value}


def dies_once(value: int, marker: str) -> dict:
    """Kill its own process (SIGKILL) on the first attempt, succeed on the next."""
    if _first_attempt(marker):
        os.kill(os.getpid(), 9)
    return {"value": value, "square": value * value}


def spin(value: int, seconds: float, pid_dir: str, log: str) -> dict:
    """Record its PID and every start in files, then compute for ``seconds``."""
    import time

    with open(os.path.join(pid_dir, f"{value}.pid"), "w") as handle:
        handle.write(str(os.getpid()))
    with open(log, "a") as handle:
        handle.write(f"{value}\n")
    end = time.monotonic() + seconds
    total = 0
    while time.monotonic() < end:
        total += sum(range(1000))
    return {"value": value, "square": value * value}


def writes_files(value: int, out: str) -> dict:
    """Write a file into its scratch folder ``out`` and return where the worker ran."""
    folder = os.path.join(out, f"run{value}")
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "note.txt"), "w") as handle:
        handle.write(f"task {value}\n")
    node = None
    try:
        import ray

        if ray.is_initialized():
            node = ray.get_runtime_context().get_node_id()
    except ImportError:
        pass
    return {"value": value, "node": node}
