"""The scripts run end to end and print what they promise (JSON on the last line)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _run(script, *args, cwd):
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "scripts", script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    return out.stdout


def test_train_writes_the_run_directory_and_json(tmp_path):
    stdout = _run(
        "train.py",
        "--size",
        "8",
        "--block",
        "4",
        "--steps",
        "30",
        "--json",
        "--no-progress",
        "--log-dir",
        str(tmp_path / "runs"),
        cwd=tmp_path,
    )
    summary = json.loads(stdout.strip().splitlines()[-1])
    for key in (
        "reward_error",
        "value_loss",
        "policy_disagreement",
        "cache_hits",
        "cache_misses",
        "seconds",
        "log_dir",
    ):
        assert key in summary
    run = summary["log_dir"]
    assert run.endswith(os.path.join("train", "gridworld8x8-d4", "MAP-B-G", "seed0"))
    names = set(os.listdir(run))
    assert {"config.json", "metrics.csv", "summary.json"} <= names
    assert any(name.startswith("events.out.tfevents") for name in names)
    with open(os.path.join(run, "metrics.csv")) as stream:
        rows = list(csv.DictReader(stream))
    assert rows[0]["step"] == "0" and "reward_error" in rows[0] and len(rows) == summary["steps"] + 1
    with open(os.path.join(run, "config.json")) as stream:
        assert json.load(stream)["algorithm"] == "MAP-B-G"
    assert "reward error" in stdout and "cache hit rate" in stdout


@pytest.mark.parametrize(
    "likelihood, prior, name", [("maxent", "uniform", "MAP-E-U"), ("policy_matching", "laplace", "MAP-J-L")]
)
def test_train_other_configurations(tmp_path, likelihood, prior, name):
    stdout = _run(
        "train.py",
        "--size",
        "8",
        "--block",
        "4",
        "--steps",
        "10",
        "--json",
        "--no-progress",
        "--likelihood",
        likelihood,
        "--prior",
        prior,
        "--optimizer",
        "adam",
        "--beta",
        "1",
        "--log-dir",
        str(tmp_path),
        cwd=tmp_path,
    )
    assert json.loads(stdout.strip().splitlines()[-1])["algorithm"] == name


def test_train_on_the_chain(tmp_path):
    stdout = _run(
        "train.py",
        "--env",
        "chain",
        "--beta",
        "1.1",
        "--json",
        "--no-progress",
        "--log-dir",
        str(tmp_path),
        cwd=tmp_path,
    )
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["policy_disagreement"] == 0.0 and summary["value_loss"] < 1e-9


@pytest.mark.slow
def test_reproduce_chain_matches_the_papers_claims(tmp_path):
    stdout = _run("reproduce_chain.py", "--points", "41", "--json", "--out", str(tmp_path / "fig.png"), cwd=tmp_path)
    result = json.loads(stdout.strip().splitlines()[-1])
    for prior in ("gaussian", "uniform"):
        assert result[prior]["map"] == pytest.approx([0.0, 1.0], abs=1e-3)
        assert result[prior]["map_policy"] == [0, 0, 0, 0, 0]
        assert result[prior]["mean_policy"][0] == 1  # the mean's policy jumps back at s1
    assert result["boundary_slope"] == pytest.approx(3.8815, abs=1e-4)
    try:
        import matplotlib  # noqa: F401  (the plot extra)
    except ImportError:
        assert "matplotlib is not installed" in stdout and not (tmp_path / "fig.png").exists()
    else:
        assert (tmp_path / "fig.png").stat().st_size > 10_000


def _has_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401  (the plot extra)
    except ImportError:
        return False
    return True


@pytest.mark.slow
def test_reproduce_timing_writes_curves_and_cache_speedups(tmp_path):
    stdout = _run("reproduce_timing.py", "--sets", "1", "--samples", "300", "--out", str(tmp_path), cwd=tmp_path)
    with open(tmp_path / "figure2.json") as stream:
        result = json.load(stream)
    assert set(result["summary"]) == {"36", "144"}
    for row in result["summary"].values():
        assert row["MAP-B"]["sets"] == row["BIRL"]["sets"] == row["cache"]["sets"] == 1
        assert row["cache"]["factorizations"]["cached"] < row["cache"]["factorizations"]["cold"]
    curves = [r for r in result["records"] if r["kind"] in ("MAP-B", "BIRL")]
    assert len(curves) == 4 and all(len(r["seconds"]) == len(r["value_loss"]) > 5 for r in curves)
    assert all(r["seconds"] == sorted(r["seconds"]) for r in curves)
    assert "cached vs cold" in stdout and "fits finished in" in stdout
    assert (tmp_path / "figure2.png").exists() == _has_matplotlib()


@pytest.mark.slow
def test_reproduce_racetrack_quick(tmp_path):
    stdout = _run(
        "reproduce_racetrack.py",
        "--quick",
        "--experts",
        "fast",
        "--processes",
        "1",
        "--out",
        str(tmp_path),
        cwd=tmp_path,
    )
    with open(tmp_path / "racetrack.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 33 and {r["n"] for r in rows if r["method"] != "expert"} == {"2"}
    assert "Table 3" in stdout and "Paired sign-flip" in stdout
    assert (tmp_path / "racetrack_rollouts.png").exists() == _has_matplotlib()


@pytest.mark.parametrize(
    "script, argument",
    [
        ("reproduce_table2.py", ["--seeds", "0"]),
        ("reproduce_racetrack.py", ["--seeds", "-2"]),
        ("train.py", ["--seeds", "0"]),
        ("reproduce_timing.py", ["--sets", "0"]),
    ],
)
def test_a_run_that_would_do_nothing_is_an_error(script, argument, tmp_path):
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "scripts", script), *argument],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert f"argument {argument[0]}: expected an int >= 1" in out.stderr
    assert not any(tmp_path.iterdir())  # nothing was written
