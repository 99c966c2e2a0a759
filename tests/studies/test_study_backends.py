"""The two study backends give the same files; results and files travel back to the driver.

Ray tests start their own private local Ray through the runner (2 CPUs, no dashboard) or a
two-node :class:`ray.cluster_utils.Cluster`, and shut down what they started.
"""

from __future__ import annotations

import json
import os

import pytest

from mapirl_paper.table2_study import table2_tasks, write_table2
from tests.studies._faults import check_retried, retry_tasks
from torch_mapirl.errors import ArgumentError
from torch_mapirl.studies import Task, grid_tasks, run_tasks, sweep_rows
from torch_mapirl.studies._progress import eta_seconds
from torch_mapirl.studies._task_execution import Outcome, land_outcome

ray = pytest.importorskip("ray")


def _small_table2(root, name: str) -> list[Task]:
    return table2_tasks(
        str(root / name / "table2"),
        methods=["MAP-B-G", "MMP"],
        columns=[(8, 2, 16)],
        seeds=range(2),
        runs_root=str(root / name / "runs"),
        overrides={"map_steps": 40, "mmp_steps": 20},
    )


def _without_timings(path: str) -> dict:
    with open(path) as handle:
        record = json.load(handle)
    return {k: v for k, v in record.items() if k not in ("seconds", "extra")}


@pytest.mark.slow
def test_both_backends_write_byte_identical_tables_and_ship_the_tensorboard_runs(tmp_path):
    by_backend = {}
    for backend in ("processes", "ray"):
        tasks = _small_table2(tmp_path, backend)
        assert len(run_tasks(tasks, backend=backend, processes=2)) == 4
        write_table2(tasks, str(tmp_path / backend))
        by_backend[backend] = tasks
    assert (tmp_path / "processes" / "table2.csv").read_bytes() == (tmp_path / "ray" / "table2.csv").read_bytes()
    # the markdown too, up to its last section: the measured seconds per fit
    tables = [(tmp_path / b / "table2.md").read_text().split("## Cost per fit")[0] for b in ("processes", "ray")]
    assert tables[0] == tables[1] and "| MMP |" in tables[0]
    for a, b in zip(by_backend["processes"], by_backend["ray"], strict=True):
        assert _without_timings(a.path) == _without_timings(b.path)
    for backend in ("processes", "ray"):
        runs = tmp_path / backend / "runs" / "table2"
        events = sorted(p.relative_to(runs).parts[:3] for p in runs.rglob("events.out.tfevents.*"))
        summaries = list(runs.rglob("summary.json"))
        assert len(summaries) == 4, f"{backend}: {summaries}"
        assert ("gridworld8x8-d16", "MAP-B-G", "seed0") in events
        assert not list((tmp_path / backend).rglob(".*.files"))  # no manifest left once finished


@pytest.mark.slow
def test_a_user_sweep_and_retried_faults_run_on_a_two_node_cluster_with_files_landing_on_the_driver(tmp_path, caplog):
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, include_dashboard=False, logging_level="warning")
        grid = {"value": [1, 2, 3, 4]}
        tasks = grid_tasks(str(tmp_path / "sweep"), "tests.studies._workers:writes_files", grid)
        for task in tasks:  # ship each task's files to the driver's folder
            task.files_argument, task.files_to = "out", str(tmp_path / "files")
        written = run_tasks(tasks + retry_tasks(tmp_path), backend="ray", max_retries=1)
        assert ray.is_initialized()  # the caller's Ray is left running
    finally:
        ray.shutdown()
        cluster.shutdown()
    rows = sweep_rows(tasks, grid)
    assert [row["value"] for row in rows] == [1, 2, 3, 4]
    assert len({row["node"] for row in rows}) == 2  # both nodes ran tasks
    assert (tmp_path / "files" / "run3" / "note.txt").read_text() == "task 3\n"
    assert os.path.basename(tasks[0].path) == "value=1.json"
    check_retried(tmp_path, written, caplog.records)  # a raised and a killed first attempt


def test_the_first_writer_wins_and_a_finished_result_is_never_rewritten(tmp_path):
    path = str(tmp_path / "r.json")
    assert land_outcome(path, Outcome({"a": 1}, {"x/f.txt": b"first"}), str(tmp_path / "files"))
    before = os.stat(path).st_mtime_ns
    assert not land_outcome(path, Outcome({"a": 2}, {"x/f.txt": b"second"}), str(tmp_path / "files"))
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": 1}
    assert os.stat(path).st_mtime_ns == before
    assert (tmp_path / "files" / "x" / "f.txt").read_bytes() == b"first"


def test_a_rerun_of_an_unfinished_task_removes_the_files_its_killed_attempt_left(tmp_path):
    path, files = str(tmp_path / "r.json"), tmp_path / "files"
    leftover = files / "run" / "events.out.tfevents.1.host.11.0"
    leftover.parent.mkdir(parents=True)
    leftover.write_bytes(b"old")
    (tmp_path / ".r.json.files").write_text(f"{leftover}\n")  # the driver died after the files
    land_outcome(path, Outcome({"a": 1}, {"run/events.out.tfevents.2.host.12.0": b"new"}), str(files))
    assert [p.name for p in (files / "run").iterdir()] == ["events.out.tfevents.2.host.12.0"]


def test_the_eta_weighs_the_remaining_cost_by_the_finished_rate():
    assert eta_seconds(0.0, 0.0, 10.0, 2) is None
    # 8 s over 4 units of cost (2 s per unit), 10 units left, 2 at once: 10 s
    assert eta_seconds(8.0, 4.0, 10.0, 2) == pytest.approx(10.0)


@pytest.mark.parametrize(
    "options,message",
    [
        ({"backend": "dask"}, r"backend must be one of \('processes', 'ray'\), got 'dask'"),
        ({"address": "auto"}, r"address='auto' needs backend='ray'"),
        ({"max_retries": -1}, r"max_retries"),
        ({"num_cpus": 0}, r"num_cpus"),
    ],
)
def test_bad_study_options_are_named(tmp_path, options, message):
    task = Task(str(tmp_path / "r.json"), "tests.studies._workers:square", {"value": 2})
    with pytest.raises(ArgumentError, match=message):
        run_tasks([task], **options)


def test_files_argument_and_files_to_go_together(tmp_path):
    task = Task(str(tmp_path / "r.json"), "tests.studies._workers:square", {"value": 2}, files_argument="out")
    with pytest.raises(ArgumentError, match=r"r\.json': files_argument and files_to go together"):
        run_tasks([task])


@pytest.mark.parametrize(
    "grid,fixed,message",
    [
        ({}, None, "grid must name at least one argument"),
        ({"beta": []}, None, r"grid\['beta'\] is empty"),
        ({"beta": [1.0]}, {"beta": 2.0}, "'beta' is both in grid and in fixed"),
        ({"prior": ["a/b"]}, None, r"grid\['prior'\] value 'a/b' gives the file name"),
        ({"beta": [float("nan")]}, None, r"grid\['beta'\] contains nan"),
        ({"flag": [True]}, None, r"grid\['flag'\] values must be str, int or float"),
    ],
)
def test_bad_grids_are_named(tmp_path, grid, fixed, message):
    with pytest.raises(ArgumentError, match=message):
        grid_tasks(str(tmp_path), "m:f", grid, fixed=fixed)


def test_every_study_script_takes_the_backend_options_and_ctrl_c_exits_130(tmp_path, monkeypatch):
    import argparse
    import pathlib

    from torch_mapirl.studies import _cli as study_cli

    scripts = pathlib.Path(__file__).resolve().parents[2] / "scripts"
    for name in ("reproduce_table2", "reproduce_racetrack", "reproduce_timing", "reproduce_posterior"):
        text = (scripts / f"{name}.py").read_text()
        assert "add_study_arguments(" in text and "run_study(" in text, name
    parser = argparse.ArgumentParser()
    study_cli.add_study_arguments(parser, 2, "workers")
    args = parser.parse_args(["--backend", "ray", "--address", "auto", "--num-cpus", "2"])
    assert study_cli.describe_backend(args) == "Ray at auto, 2 CPU per task"

    def interrupted(*_, **__):
        raise KeyboardInterrupt

    monkeypatch.setattr(study_cli, "run_tasks", interrupted)
    with pytest.raises(SystemExit) as exit_info:
        study_cli.run_study([], parser.parse_args([]))
    assert exit_info.value.code == 130


def test_the_progress_bar_shows_the_eta_of_the_finished_rate(capsys):
    pytest.importorskip("tqdm")
    from torch_mapirl.studies._progress import StudyProgress

    bar = StudyProgress([3.0, 1.0, 1.0], enabled=True)
    assert bar.task_done(3.0, 6.0, parallel=1) == pytest.approx(4.0)  # 2 s per unit, 2 units left
    bar.close()
    assert "eta 00:04" in capsys.readouterr().err
