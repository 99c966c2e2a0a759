"""The Table 2 study: resumable parallel tasks, well-formed CSV/Markdown, every method runs."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

import torch_mapirl as mi
from mapirl_paper.paper import TABLE2
from mapirl_paper.table2 import METHODS, fit_method
from mapirl_paper.table2_study import CSV_COLUMNS, is_number, table2_tasks, write_table2
from torch_mapirl.studies import Task, run_tasks

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
WORKER = "tests.studies._workers:square"
TINY = {"birl_samples": 200, "map_steps": 40, "mmp_steps": 20, "natpm_steps": 10}


def _read(path):
    with open(path) as handle:
        return handle.read()


def _tasks(tmp_path, values, **extra):
    return [Task(str(tmp_path / f"r{v}.json"), WORKER, {"value": v, **extra}, cost=v) for v in values]


@pytest.mark.slow
@pytest.mark.parametrize("processes", [1, 2])
def test_interrupted_study_resumes_without_redoing_or_losing_fits(tmp_path, processes):
    marker = str(tmp_path / "executions.txt")
    tasks = _tasks(tmp_path, range(6), marker=marker, fail_on=3)
    with pytest.raises(RuntimeError, match="task 3 was interrupted"):
        run_tasks(tasks, processes=processes)
    finished = {t.path: _read(t.path) for t in tasks if os.path.exists(t.path)}
    assert str(tmp_path / "r3.json") not in finished and len(finished) >= 1
    # the rerun (the "interruption" gone) runs exactly the missing fits and leaves the others alone
    again = [Task(t.path, WORKER, {"value": t.arguments["value"], "marker": marker}, t.cost) for t in tasks]
    before = _read(marker).split()
    written = run_tasks(again, processes=processes)
    assert sorted(written) == sorted(t.path for t in tasks if t.path not in finished)
    assert all(_read(path) == text for path, text in finished.items())
    after = _read(marker).split()[len(before) :]
    assert sorted(int(v) for v in after) == sorted(int(t.arguments["value"]) for t in tasks if t.path not in finished)
    assert [json.loads(_read(t.path))["square"] for t in tasks] == [v * v for v in range(6)]
    assert run_tasks(again, processes=processes) == []  # nothing left to do


def test_study_argument_errors(tmp_path):
    with pytest.raises(mi.errors.ArgumentError, match="processes must be an int >= 1; got 0"):
        run_tasks([], processes=0)
    with pytest.raises(mi.errors.ArgumentError, match="two tasks write the same result file"):
        run_tasks(_tasks(tmp_path, [1]) * 2)
    with pytest.raises(mi.errors.ArgumentError, match="method must be one of"):
        fit_method("MAP-X-G", None)
    with pytest.raises(mi.errors.ArgumentError, match="overrides has unknown hyperparameters \\['chain'\\]"):
        fit_method("MMP", None, overrides={"chain": 1})


def test_every_method_fits_a_small_gridworld_and_the_table_is_well_formed(tmp_path):
    # the real methods on an 8×8 grid with 4 features, two sets each, in-process
    tasks = table2_tasks(
        str(tmp_path), columns=[(8, 4, 4)], seeds=range(2), runs_root=str(tmp_path / "runs"), overrides=TINY
    )
    run_tasks(tasks, processes=1)
    rows = write_table2(tasks, str(tmp_path))
    with open(tmp_path / "table2.csv") as handle:
        read = list(csv.DictReader(handle))
    assert tuple(read[0]) == CSV_COLUMNS and len(read) == len(METHODS) * 2 == len(rows)
    assert {r["method"] for r in read} == set(METHODS) and {r["grid"] for r in read} == {"8x8"}
    assert all(is_number(r["mean"]) and float(r["std"]) >= 0 and r["n"] == "2" and r["paper"] == "" for r in read)
    record = json.loads(_read(tasks[0].path))
    assert {"reward_error", "value_loss", "policy_disagreement", "seconds", "weight", "true_weight"} <= set(record)
    # every fit has its TensorBoard run with the eval tags
    for method in METHODS:
        run = tmp_path / "runs" / "table2" / "gridworld8x8-d4" / method / "seed0"
        assert any(name.startswith("events.out.tfevents") for name in os.listdir(run)), method
    markdown = (tmp_path / "table2.md").read_text()
    assert "| MAP-B-G |" in markdown and "n.a." in markdown  # no paper value for an 8×8 grid


def test_claims_are_checked_on_ours_and_on_the_papers_numbers():
    from mapirl_paper.table2_study import check_claims

    def row(method, metric, mean, paper):
        return {"method": method, "grid": "24x24", "features": 36, "metric": metric, "mean": mean, "paper": paper}

    rows = [
        row("MAP-B-G", "value_loss", "0.2", "0.16"),
        row("MMP", "value_loss", "0.1", "10.74"),
        row("MAP-B-G", "reward_error", "0.7", "0.83"),
        row("BIRL-G", "reward_error", "", "0.86"),
    ]
    claims = {c["claim"]: c for c in check_claims(rows)}
    mmp = claims["MMP has a poor V gap (worse than MAP-B-G)"]
    assert mmp["holds"] is False and mmp["paper_holds"] is True
    birl = claims["MAP-B beats BIRL (Gaussian prior), ‖w*−w^L‖"]
    assert birl["holds"] is None and birl["paper_holds"] is True
    assert len(claims) == 2  # claims whose methods are absent are skipped


def test_missing_cells_have_an_empty_mean(tmp_path):
    tasks = table2_tasks(str(tmp_path / "fits"), methods=["MMP"], columns=[(24, 4, 36)], seeds=range(1), runs_root=None)
    rows = write_table2(tasks, str(tmp_path))
    assert [(r["mean"], r["n"], r["paper"]) for r in rows] == [("", 0, "0.85"), ("", 0, "10.74")]


@pytest.mark.slow
def test_quick_mode_writes_the_paper_column_beside_ours(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "scripts", "reproduce_table2.py"),
            "--quick",
            "--out",
            str(tmp_path),
            "--runs",
            str(tmp_path / "runs"),
            "--processes",
            "2",
            "--no-progress",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    with open(tmp_path / "table2.csv") as handle:
        read = list(csv.DictReader(handle))
    assert len(read) == 20 and all(r["grid"] == "24x24" and r["features"] == "36" and r["n"] == "2" for r in read)
    for row in read:
        assert float(row["paper"]) == TABLE2[row["metric"]][row["method"]][0]
        assert is_number(row["mean"])
    assert "MAP-B-G" in out.stdout and "finished in" in out.stdout
