"""Rust (1987) Table IX from the committed panel: our estimates beside the paper's, within the explained gaps."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import torch_mapirl as mi
from mapirl_paper.rust1987 import PAPER_TABLE_IX, estimate_rust, load_panel, replacement_probabilities

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PANEL = os.path.join(ROOT, "data", "rust1987", "rust_bus_original.csv")


@pytest.fixture(scope="module")
def group4():
    return load_panel(PANEL, (4,))


@pytest.mark.parametrize("beta", [0.9999, 0.0])
def test_group_4_matches_table_ix_within_the_data_conversion(group4, beta):
    row = estimate_rust(group4, "group 4", beta, "paper")
    paper = PAPER_TABLE_IX["group 4"][beta]
    assert row.observations == paper["N"] == 4292 and row.buses == 37
    # the estimates: within 2%, and within 0.15 of the paper's standard error
    for ours, key in ((row.theta_1, "theta_1"), (row.RC, "RC")):
        assert ours == pytest.approx(paper[key], rel=0.02)
        assert abs(ours - paper[key]) < 0.15 * paper[f"{key}_se"]
    # Rust reports BHHH (outer-product) standard errors: ours of that kind are within 5%
    assert row.se_opg_theta_1 == pytest.approx(paper["theta_1_se"], rel=0.05)
    assert row.se_opg_RC == pytest.approx(paper["RC_se"], rel=0.05)
    assert row.choice_ll == pytest.approx(paper["choice_ll"], abs=0.3)


def test_the_estimated_transitions_are_near_rusts(group4):
    row = estimate_rust(group4, "group 4", 0.9999, "estimated")
    assert row.p0 == pytest.approx(0.3919, abs=0.01) and row.p1 == pytest.approx(0.5953, abs=0.01)
    # full log-likelihood: the choices' plus the 4292 increments'
    assert row.transition_ll == pytest.approx(4292 * sum(p * np.log(p) for p in (row.p0, row.p1, row.p2)), rel=1e-12)


def test_a_lower_replacement_cost_raises_replacement_at_every_mileage(group4):
    row = estimate_rust(group4, "group 4", 0.9999, "paper")
    curves = replacement_probabilities(row, (0.5, 1.0, 1.5))
    assert (curves[0.5] > curves[1.0]).all() and (curves[1.0] > curves[1.5]).all()
    assert curves[1.0][-1] > 10 * curves[1.0][0]  # replacing grows more likely with mileage


def test_an_altered_panel_is_refused(tmp_path):
    altered = tmp_path / "panel.csv"
    shutil.copy(PANEL, altered)
    data = bytearray(altered.read_bytes())
    data[200] = ord("9") if data[200] != ord("9") else ord("8")
    altered.write_bytes(bytes(data))
    with pytest.raises(mi.errors.FileFormatError, match="SHA-256"):
        load_panel(str(altered), (4,))


@pytest.mark.slow
def test_the_script_writes_its_table(tmp_path):
    script = os.path.join(ROOT, "scripts", "reproduce_rust.py")
    done = subprocess.run(
        [sys.executable, script, "--samples", "group 4", "--betas", "0", "--no-plot", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "paper 71.5133" in done.stdout
    table = (tmp_path / "rust1987.md").read_text()
    assert "| group 4 | 0 | estimated | 4292 |" in table
    bad = subprocess.run([sys.executable, script, "--betas", "1.5"], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "--betas must lie in [0, 1)" in bad.stderr
