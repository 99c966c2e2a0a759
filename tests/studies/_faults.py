"""Fault-injecting tasks shared by the study tests of both backends."""

from __future__ import annotations

import json
import os

from torch_mapirl.studies import Task


def retry_tasks(folder) -> list[Task]:
    """A task that raises on its first attempt, one whose first worker is killed, a plain one."""
    return [
        Task(str(folder / "flaky.json"), "tests.studies._workers:flaky", {"value": 3, "marker": str(folder / "f")}),
        Task(str(folder / "dies.json"), "tests.studies._workers:dies_once", {"value": 4, "marker": str(folder / "d")}),
        Task(str(folder / "plain.json"), "tests.studies._workers:square", {"value": 5}),
    ]


def check_retried(folder, written: list[str], records) -> None:
    """The three tasks of :func:`retry_tasks` finished, and the two retries were logged with their cause."""
    assert {"dies.json", "flaky.json", "plain.json"} <= {os.path.basename(p) for p in written}
    assert json.loads((folder / "flaky.json").read_text())["square"] == 9
    assert json.loads((folder / "dies.json").read_text())["square"] == 16
    retried = [r.getMessage() for r in records if "retrying" in r.getMessage()]
    assert len(retried) == 2
    assert any("injected failure of task 3" in m for m in retried)
    assert any("dies.json" in m and "WorkerDied" in m for m in retried)
