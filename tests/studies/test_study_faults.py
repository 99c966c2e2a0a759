"""Faults of a study on both backends: retried failures and deaths, a killed driver, Ctrl-C.

Every test that starts Ray starts its own private local Ray (2 CPUs, no dashboard)
through the runner, which shuts it down; a driver subprocess runs in its own session, and
whatever of it is left after the test is killed with its process group.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.studies._faults import check_retried, retry_tasks
from tests.studies._study_driver import tasks as driver_tasks
from torch_mapirl.errors import TaskFailedError
from torch_mapirl.studies import Task, run_tasks

HAVE_RAY = importlib.util.find_spec("ray") is not None
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_a_raising_and_a_killed_first_attempt_are_retried_and_the_study_completes(tmp_path, caplog):
    # on Ray: test_study_backends.py's two-node cluster test runs the same tasks
    written = run_tasks(retry_tasks(tmp_path), processes=2, max_retries=1)
    check_retried(tmp_path, written, caplog.records)


def test_a_worker_that_dies_on_every_attempt_fails_the_study_naming_its_task(tmp_path):
    marker = tmp_path / "d"
    task = Task(str(tmp_path / "dies.json"), "tests.studies._workers:dies_once", {"value": 4, "marker": str(marker)})
    with pytest.raises(
        TaskFailedError, match=r"dies\.json' failed on all 1 attempts; the last: worker process \d+ died"
    ):
        run_tasks([task], processes=2, max_retries=0)
    assert not (tmp_path / "dies.json").exists()


def _descendants(pid: int) -> set[int]:
    children = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    parent = int(handle.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(parent, set()).add(int(entry))
    found, frontier = set(), [pid]
    while frontier:
        for child in children.get(frontier.pop(), ()):
            if child not in found:
                found.add(child)
                frontier.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie computes nothing
    except OSError:
        return False


def _wait_for(condition, seconds: float, what: str) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {seconds} s waiting for {what}")
        time.sleep(0.2)


def _fingerprint(path) -> tuple:
    return hashlib.sha256(path.read_bytes()).hexdigest(), os.stat(path).st_mtime_ns


def _start_driver(backend: str, folder, seconds: float, **options) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tests.studies._study_driver", backend, str(folder), str(seconds)],
        cwd=ROOT,
        start_new_session=True,  # its process group is ours to clean up
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **options,
    )


def _kill_group(driver: subprocess.Popen) -> None:
    try:
        os.killpg(driver.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    driver.communicate()


BOTH = ["processes", pytest.param("ray", marks=pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed"))]


@pytest.mark.slow
@pytest.mark.parametrize("backend", BOTH)
def test_a_driver_killed_mid_study_leaves_no_worker_and_the_rerun_redoes_nothing(tmp_path, backend):
    results, pids = tmp_path / "results", tmp_path / "pids"
    driver = _start_driver(backend, tmp_path, 120.0)
    try:
        _wait_for(
            lambda: (
                all((results / f"{v}.json").exists() for v in (0, 1))
                and all((pids / f"{v}.pid").exists() for v in (2, 3))
            ),
            90,
            "the quick tasks to finish and the slow ones to start",
        )
        workers = {int((pids / f"{v}.pid").read_text()) for v in (0, 1, 2, 3)}
        if backend == "processes":
            workers |= _descendants(driver.pid)  # the pool and Python's resource tracker too
        finished = {v: _fingerprint(results / f"{v}.json") for v in (0, 1)}
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
        _wait_for(lambda: not any(_alive(pid) for pid in workers), 15, f"workers {sorted(workers)} to exit")
    finally:
        _kill_group(driver)

    written = run_tasks(driver_tasks(str(tmp_path), 0.0), backend=backend, processes=2)
    assert sorted(os.path.basename(p) for p in written) == ["2.json", "3.json"]
    assert {v: _fingerprint(results / f"{v}.json") for v in (0, 1)} == finished
    starts = (tmp_path / "starts.log").read_text().split()
    assert sorted(starts) == ["0", "1", "2", "2", "3", "3"]  # the quick fits ran once


BOTH = ["processes", pytest.param("ray", marks=pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed"))]


@pytest.mark.slow
@pytest.mark.parametrize("backend", BOTH)
def test_ctrl_c_cancels_the_tasks_in_flight_and_says_how_to_resume(tmp_path, backend):
    pids = tmp_path / "pids"
    driver = _start_driver(backend, tmp_path, 120.0)
    try:
        _wait_for(lambda: all((pids / f"{v}.pid").exists() for v in (2, 3)), 90, "the slow tasks to start")
        workers = {int((pids / f"{v}.pid").read_text()) for v in (2, 3)}
        os.kill(driver.pid, signal.SIGINT)
        _, err = driver.communicate(timeout=60)
        assert driver.returncode != 0
        assert "tasks in flight were cancelled. Run the same command again to resume" in err
        _wait_for(lambda: not any(_alive(pid) for pid in workers), 15, f"workers {sorted(workers)} to exit")
    finally:
        _kill_group(driver)
    assert not (tmp_path / "results" / "2.json").exists()
