"""Study bookkeeping: a damaged result is redone, and one grid value never names two tasks."""

from __future__ import annotations

import json
import logging

import pytest

import torch_mapirl as mi
from torch_mapirl.studies import Task, grid_tasks, run_tasks


def test_a_truncated_result_is_moved_aside_and_computed_again(tmp_path, caplog):
    good, cut = tmp_path / "good.json", tmp_path / "cut.json"
    tasks = [Task(str(path), "tests.studies._workers:square", {"value": v}) for path, v in ((good, 2), (cut, 3))]
    assert sorted(run_tasks(tasks)) == sorted([str(good), str(cut)])
    text = cut.read_text()
    cut.write_text(text[: len(text) // 2])  # damaged after it was written
    (tmp_path / "cut.json.damaged").write_text("an earlier one")
    with caplog.at_level(logging.WARNING):
        assert run_tasks(tasks) == [str(cut)]  # only the damaged one runs again
    assert json.loads(cut.read_text())["square"] == 9
    assert (tmp_path / "cut.json.damaged2").read_text() == text[: len(text) // 2]  # kept, not deleted
    assert any("cut.json' is not valid JSON" in r.getMessage() and "damaged2" in r.getMessage() for r in caplog.records)
    cut.write_text("[1, 2]\n")  # valid JSON, but no result object
    assert run_tasks(tasks) == [str(cut)]
    assert run_tasks(tasks) == []


@pytest.mark.parametrize(
    ("values", "pair"),
    [([1, "1"], "1 and '1'"), ([1, 1.0], "1 and 1.0"), ([2, 3, 2], "2 and 2"), (["a", "a"], "'a' and 'a'")],
)
def test_grid_values_that_are_one_task_twice_are_refused(tmp_path, values, pair):
    with pytest.raises(mi.errors.ArgumentError, match=f"grid\\['beta'\\] holds {pair}, which would be one task twice"):
        grid_tasks(str(tmp_path), "tests.studies._workers:square", {"beta": values})
    assert len(grid_tasks(str(tmp_path), "m:f", {"beta": [1, 2.5, "x"]})) == 3


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("bogus:1234", "no Ray cluster answers at address 'bogus:1234' \\(gaierror"),
        ("127.0.0.1:1", "no Ray cluster answers at address '127.0.0.1:1' \\(ConnectionRefusedError"),
        ("ray://bogus:10001", "no Ray cluster answers at address 'ray://bogus:10001'"),
        ("nonsense", "address 'nonsense' is not 'host:port', 'ray://host:port' or 'auto'"),
    ],
)
def test_a_ray_address_nobody_answers_at_fails_within_seconds(tmp_path, address, message):
    """ray.init retried such addresses for minutes; the backend refuses them before it starts."""
    import time

    pytest.importorskip("ray")
    started = time.monotonic()
    task = Task(str(tmp_path / "never.json"), "tests.studies._workers:square", {"value": 1})
    with pytest.raises(mi.errors.ArgumentError, match=message):
        run_tasks([task], backend="ray", address=address)
    assert time.monotonic() - started < 30  # the connection probe waits 5 s at most; imports take the rest
    assert not (tmp_path / "never.json").exists()


def test_the_reachability_probe_accepts_a_listening_address_and_ipv6_literals():
    import socket

    from torch_mapirl.studies._backends.ray_cluster import check_reachable

    for family, host, spelled in ((socket.AF_INET, "127.0.0.1", "127.0.0.1"), (socket.AF_INET6, "::1", "[::1]")):
        with socket.socket(family) as server:
            server.bind((host, 0))
            server.listen()
            port = server.getsockname()[1]
            check_reachable(f"{spelled}:{port}")  # something answers: no error
            check_reachable(f"ray://{spelled}:{port}")
