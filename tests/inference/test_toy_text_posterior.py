"""benchmarks/toy_text_posterior.py: a cell runs, is written, is skipped on a rerun, and prints as a table."""

from __future__ import annotations

import json

import pytest

from tests.helpers import load_script


def _benchmark():
    return load_script("benchmarks/toy_text_posterior.py").main


@pytest.mark.slow
def test_a_short_cell_is_recorded_kept_on_a_rerun_and_tabled(tmp_path, capsys):
    main, out = _benchmark(), tmp_path / "cells.json"
    argv = ["--envs", "CliffWalking-v1", "--betas", "10", "--draws", "8", "--warmup", "4", "--thinning", "2"]
    [cell] = main([*argv, "--out", str(out)])
    run = cell["elliptical"]
    assert (cell["env"], cell["beta"], cell["thinning"], cell["states"]) == ("CliffWalking-v1", 10.0, 2, 48)
    assert len(run["mean"]) == 48 and run["potential_calls"] > 4 * (4 + 16) and run["problems"]  # 8 draws: too few
    assert json.loads(out.read_text()) == [cell]
    assert (cell["blocks"], run["blocks_per_iteration"]) == ("auto", 7)  # round(√48)
    assert main([*argv, "--out", str(out)]) == [cell]  # done cells are skipped, not rerun
    one = main([*argv, "--blocks", "1", "--out", str(out)])  # another cell: one ellipse through all 48
    assert len(one) == 2 and one[1]["elliptical"]["blocks_per_iteration"] == 1
    main(["--table", str(out)])
    table = capsys.readouterr().out.splitlines()
    assert table[-2].startswith("| CliffWalking-v1 | 10 | elliptical | 1 | 4 × (4 + 8 × 2) |")
    assert table[-1].startswith("| CliffWalking-v1 | 10 | elliptical | 7 | 4 × (4 + 8 × 2) |")


@pytest.mark.slow
def test_nuts_alone_runs_the_asked_shape_and_is_keyed_by_its_draws(tmp_path, capsys):
    main, out = _benchmark(), tmp_path / "cells.json"
    argv = ["--envs", "CliffWalking-v1", "--betas", "1", "--nuts-only", "--warmup", "4", "--out", str(out)]
    [cell] = main([*argv, "--draws", "6"])
    assert (cell["thinning"], cell["draws"], cell["warmup"]) == (0, 6, 4) and "elliptical" not in cell
    assert (cell["nuts"]["draws"], cell["nuts"]["warmup"]) == (6, 4) and len(cell["nuts"]["mean"]) == 48
    assert main([*argv, "--draws", "6"]) == [cell]  # done: skipped
    assert len(main([*argv, "--draws", "8"])) == 2  # more draws: another cell
    main(["--table", str(out)])
    rows = capsys.readouterr().out.splitlines()[-2:]
    assert [r.split(" | ")[4] for r in rows] == ["4 × (4 + 6)", "4 × (4 + 8)"]
