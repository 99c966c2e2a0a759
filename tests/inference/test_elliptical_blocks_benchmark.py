"""benchmarks/elliptical_blocks.py: a row is measured, written, skipped on a rerun, and tabled."""

from __future__ import annotations

import json

import pytest

from tests.helpers import load_script


@pytest.mark.slow
def test_rows_are_measured_kept_on_a_rerun_and_tabled(tmp_path, capsys):
    main, out = load_script("benchmarks/elliptical_blocks.py").main, tmp_path / "rows.json"
    argv = ["--envs", "CliffWalking-v1", "--betas", "10", "--blocks", "1", "auto", "--budget", "400"]
    rows = main([*argv, "--out", str(out)])
    assert [r["blocks"] for r in rows] == [1, 7]  # auto: round(√48)
    for row in rows:
        assert row["evaluations"] >= 2 * 40 and 1.0 <= row["evaluations_per_slice"] < 12
        assert row["ess_min"] <= row["ess_median"] and row["ess_min_per_1000"] > 0
    assert rows[1]["iterations"] < rows[0]["iterations"]  # the same budget buys fewer sweeps of 7 blocks
    assert json.loads(out.read_text()) == rows
    assert main([*argv, "--out", str(out)]) == rows  # done rows are skipped
    capsys.readouterr()
    main(["--table", "--out", str(out)])
    lines = capsys.readouterr().out.splitlines()
    assert lines[2].startswith("| CliffWalking-v1 | 10 | 48 | 1 |") and lines[3].startswith(
        "| CliffWalking-v1 | 10 | 48 | 7 |"
    )
