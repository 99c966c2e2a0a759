"""Tables 3–4 machinery: a short MAP-B fit drives to the goal; the CSV and the tests are right."""

from __future__ import annotations

import csv

import pytest

import torch_mapirl as mi
from mapirl_paper.racetrack import (
    CSV_COLUMNS,
    WEIGHT_QUANTITIES,
    fit_racetrack,
    racetrack_tasks,
    sign_flip_test,
    write_racetrack,
)
from torch_mapirl.envs._racetrack import STATISTICS
from torch_mapirl.studies import run_tasks


def test_short_map_b_fit_on_the_fast_expert_reaches_the_goal():
    record = fit_racetrack("fast", "MAP-B", 0, {"map_steps": 40})
    stats = record["statistics"]
    assert stats["reach_probability"] > 0.99 and stats["steps_to_goal"] < 26
    assert stats["steps_high"] > 8  # it drives fast, like its expert
    assert all(abs(w) <= 2 for w in record["weight"]) and len(record["demonstration_lengths"]) == 5


def test_sign_flip_test_is_exact():
    assert sign_flip_test([1.0, 2.0, 0.5, 3.0, 1.5]) == pytest.approx(2 / 32)  # only all-+ and all-−
    assert sign_flip_test([1.0, -1.0, 2.0, -2.0]) == 1.0
    assert 0.05 < sign_flip_test([1.0, 2.0, -0.5, 3.0, 1.5]) < 0.2
    # rounding-level differences are zeros, not nine agreeing signs
    assert sign_flip_test([-5.9] + [-1e-13] * 9) == 1.0
    assert sign_flip_test([-1e-8] * 10) == 1.0 and sign_flip_test([-1e-8] * 10, atol=1e-12) == pytest.approx(2 / 1024)
    with pytest.raises(mi.errors.ArgumentError, match="n must be <= 20, got 21"):
        sign_flip_test([1.0] * 21)


def test_tables_are_well_formed(tmp_path):
    tasks = racetrack_tasks(
        str(tmp_path / "racetrack"), experts=("fast",), seeds=range(2), overrides={"birl_samples": 30, "map_steps": 20}
    )
    run_tasks(tasks, processes=1)
    rows, tests = write_racetrack(tasks, str(tmp_path))
    with open(tmp_path / "racetrack.csv") as handle:
        read = list(csv.DictReader(handle))
    assert tuple(read[0]) == CSV_COLUMNS and len(read) == 3 * (len(WEIGHT_QUANTITIES) + len(STATISTICS))
    assert {r["method"] for r in read} == {"expert", "BIRL", "MAP-B"}
    assert all(r["paper"] != "" for r in read)  # the fast expert has paper values everywhere
    by = {(r["method"], r["quantity"]): r for r in read}
    assert by[("MAP-B", "w_goal")]["paper"] == "1.00" and by[("BIRL", "steps_to_goal")]["paper"] == "32.98"
    assert by[("expert", "w_high")]["mean"] == "0.1000" and by[("MAP-B", "steps_high")]["n"] == "2"
    assert set(tests["fast"]) == set(STATISTICS) and tests["fast"]["steps_to_goal"]["n"] == 2
    assert "Table 4" in (tmp_path / "racetrack.md").read_text()


def test_bad_method_and_override():
    with pytest.raises(mi.errors.ArgumentError, match="method must be one of"):
        fit_racetrack("fast", "MMP", 0)
    with pytest.raises(mi.errors.ArgumentError, match="unknown hyperparameters \\['chain'\\]"):
        fit_racetrack("fast", "BIRL", 0, {"chain": 3})
    with pytest.raises(mi.errors.ArgumentError, match="expert must be one of"):
        fit_racetrack("medium", "BIRL", 0)
