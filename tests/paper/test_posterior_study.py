"""The posterior study drivers end to end on tiny settings: records, the CSV/markdown, the figure."""

from __future__ import annotations

import csv
import json

import pytest

from mapirl_paper.posterior import UNIFORM_SETTINGS, fit_nuts_cell, prior_settings, valuewalk_posterior
from mapirl_paper.posterior_table import (
    CSV_COLUMNS,
    _fit_path,
    figure_gridworld,
    posterior_tasks,
    write_posterior_table,
)
from torch_mapirl.studies import run_tasks

pytest.importorskip("pyro")
TINY = {"num_chains": 2, "warmup_steps": 4, "num_samples": 8}


@pytest.mark.slow
def test_table2_nuts_cells_write_the_csv_markdown_and_figure(tmp_path, monkeypatch):
    monkeypatch.setattr("mapirl_paper.posterior.NUTS_SETTINGS", TINY)
    tasks = posterior_tasks(str(tmp_path), columns=[(24, 4)], priors=["gaussian"], seeds=[0])
    assert len(tasks) == 1 and tasks[0].path.endswith("BIRL-G/24x24-d36/seed0.json")
    assert run_tasks(tasks) == [tasks[0].path]
    assert run_tasks(tasks) == []  # finished fits are not redone
    with open(tasks[0].path) as handle:
        record = json.load(handle)
    assert record["method"] == "BIRL-G (NUTS)" and record["sampler"]["chains"] == 2
    assert set(record["map"]) == {"reward_error", "value_loss", "policy_disagreement"}
    csv_path = tmp_path / "table.csv"
    markdown = write_posterior_table(str(tmp_path), csv_path=str(csv_path))
    with open(csv_path) as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS and {r["method"] for r in rows} == {"BIRL-G (NUTS)", "MAP-B-G (same sets)"}
    assert "BIRL-G (NUTS)" in markdown
    pytest.importorskip("matplotlib")  # the figure needs the plot extra
    summary = json.loads(figure_gridworld(str(tmp_path), path=str(tmp_path / "figure.png")))
    assert (tmp_path / "figure.png").stat().st_size > 0 and 0 <= summary["mean_expert_action_probability"] <= 1


def test_valuewalk_setting_is_the_published_one():
    posterior, policy = valuewalk_posterior(0)
    likelihood = posterior.likelihood
    assert likelihood.mdp.num_states == 144 and likelihood.mdp.discount == 0.9 and likelihood.beta == 1.0
    assert likelihood.demonstrations.total_steps == 50 and posterior.theta().numel() == 144
    assert float(posterior.prior.scale) == 10.0 and policy.shape == (144,)


def test_fit_paths_name_prior_column_and_set(tmp_path):
    assert _fit_path(str(tmp_path), "uniform", 32, 1024, 3, "pt").endswith("BIRL-U/32x32-d1024/seed3.pt")
    assert fit_nuts_cell.__doc__


def test_birl_u_defaults_to_elliptical_slices_with_one_block_per_coordinate(tmp_path):
    """Without a named kernel BIRL-U gets the sampler that works under the box at β = 100, not NUTS."""
    tasks = posterior_tasks(str(tmp_path), columns=[(24, 2)], priors=["gaussian", "uniform"], seeds=[0])
    gaussian, uniform = (task.arguments["settings"] for task in tasks)
    assert gaussian is None  # BIRL-G: NUTS_SETTINGS as they are
    assert uniform == {**UNIFORM_SETTINGS, "blocks": 144} and uniform["kernel"] == "elliptical"
    # the user's shape wins over the default's, and the blocks stay d
    shorter = prior_settings("uniform", 576, {"warmup_steps": 100, "thinning": 1})
    assert shorter["warmup_steps"] == 100 and shorter["thinning"] == 1 and shorter["blocks"] == 576
    assert shorter["num_samples"] == UNIFORM_SETTINGS["num_samples"]
    # naming a kernel opts out of the default altogether
    assert prior_settings("uniform", 36, {"kernel": "nuts"}) == {"kernel": "nuts"}
    assert prior_settings("gaussian", 36, {"warmup_steps": 500}) == {"warmup_steps": 500}


def test_a_rerun_of_some_cells_keeps_the_rows_of_the_others(tmp_path):
    """The table grows by cells: rows of cells without fits in this run stay; rerun cells are replaced."""
    csv_path = tmp_path / "table.csv"
    old = [
        {"method": m, "grid": g, "features": d, "metric": "reward_error", "mean": "1.0", "std": "0.0", "n": 1}
        for m in ("BIRL-G (NUTS)", "MAP-B-G (same sets)")
        for g, d in (("24x24", 36), ("32x32", 64))
    ]
    with open(csv_path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, CSV_COLUMNS, restval="")
        writer.writeheader()
        writer.writerows(old)
    record = {
        "method": "BIRL-G (NUTS)", "grid": "32x32", "features": 64, "seed": 0, "ess_min": 100.0, "rhat_max": 1.01,
        "seconds": 5.0, "reward_error": 0.5, "value_loss": 0.1, "policy_disagreement": 0.2,
        "map": {"reward_error": 0.6, "value_loss": 0.2, "policy_disagreement": 0.3},
    }  # fmt: skip
    fits = tmp_path / "fits" / "BIRL-G" / "32x32-d64"
    fits.mkdir(parents=True)
    (fits / "seed0.json").write_text(json.dumps(record))
    write_posterior_table(str(tmp_path), csv_path=str(csv_path))
    with open(csv_path) as handle:
        rows = list(csv.DictReader(handle))
    kept = [r for r in rows if r["grid"] == "24x24"]
    assert {r["method"] for r in kept} == {"BIRL-G (NUTS)", "MAP-B-G (same sets)"} and all(
        r["mean"] == "1.0" for r in kept
    )
    redone = [r for r in rows if r["grid"] == "32x32" and r["metric"] == "reward_error"]
    assert sorted(r["mean"] for r in redone) == ["0.5000", "0.6000"]


@pytest.mark.slow
def test_a_birl_u_cell_by_elliptical_slices_is_named_after_its_kernel(tmp_path, monkeypatch):
    monkeypatch.setattr("mapirl_paper.posterior.NUTS_SETTINGS", TINY)
    settings = {"kernel": "elliptical", "blocks": 36, "thinning": 2}
    [task] = posterior_tasks(str(tmp_path), columns=[(24, 4)], priors=["uniform"], seeds=[0], settings=settings)
    run_tasks([task])
    with open(task.path) as handle:
        record = json.load(handle)
    assert record["method"] == "BIRL-U (elliptical slices)" and record["settings"]["blocks"] == 36
    assert record["sampler"]["kernel"] == "elliptical" and record["sampler"]["draws"] == 8
    markdown = write_posterior_table(str(tmp_path), csv_path=str(tmp_path / "table.csv"))
    assert "| BIRL-U (elliptical slices) | 24x24 | 36 | reward_error |" in markdown
    assert "| BIRL-U (table2.csv) | 24x24 | 36 | reward_error |" in markdown  # PolicyWalk's row beside it
    assert "| MAP-B-U (table2.csv) | 24x24 | 36 |" in markdown
