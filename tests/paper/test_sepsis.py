"""The ICU-Sepsis MDP as committed, its soft-choice reward, and the posterior over optimal actions."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper.sepsis import (
    DEATH,
    END,
    SURVIVAL,
    SoftOutcomeReward,
    load_sepsis,
    optimal_action_probabilities,
)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MDP_FILE = os.path.join(ROOT, "data", "icu_sepsis", "icu_sepsis_mdp.npz")


@pytest.fixture(scope="module")
def problem():
    return load_sepsis(MDP_FILE)


def test_the_committed_mdp_is_a_valid_model(problem):
    mdp = problem.mdp
    assert (mdp.num_states, mdp.num_actions, mdp.num_features) == (716, 25, 4)
    torch.testing.assert_close(problem.clinician_policy.sum(-1), torch.ones(716, dtype=torch.float64))
    dense = mdp.dense_transitions()
    assert float(dense[DEATH, :, END].min()) == 1.0 and float(dense[SURVIVAL, :, END].min()) == 1.0
    assert float(dense[END, :, END].min()) == 1.0  # the end state absorbs
    assert float(problem.clinician_policy[:DEATH].max(-1).values.min()) > 0


def test_the_outcome_offset_leaves_the_end_states_worth_their_outcome_only(problem):
    mdp = problem.mdp
    reward_model = SoftOutcomeReward(mdp)
    with torch.no_grad():
        reward_model.linear.weight.copy_(torch.tensor([2.0, 0.0, 0.0, 0.0], dtype=torch.float64))
    likelihood = mi.SoftChoiceLikelihood(mdp, mi.Demonstrations.from_pairs([0], [0]))
    _, values = likelihood.fixed_point(reward_model())
    assert float(values[END]) == pytest.approx(0.0, abs=1e-9)
    assert float(values[SURVIVAL]) == pytest.approx(2.0, abs=1e-9)
    assert float(values[DEATH]) == pytest.approx(-2.0, abs=1e-9)


def test_optimal_action_probabilities_count_each_draws_policy(problem):
    mdp = problem.mdp
    draws = torch.tensor([[1.0, 0.1, 0.2, 0.5], [1.0, 0.1, 0.0, 0.0], [0.2, 1.0, 0.3, 0.3]], dtype=torch.float64)
    shares = optimal_action_probabilities(mdp, draws, batch=2)
    expected = torch.zeros(716, 25, dtype=torch.float64)
    for draw in draws:
        policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(draw)).policy
        expected[torch.arange(716), policy] += 1 / 3
    torch.testing.assert_close(shares, expected)


def test_an_altered_mdp_file_is_refused(tmp_path):
    altered = tmp_path / "mdp.npz"
    shutil.copy(MDP_FILE, altered)
    data = bytearray(altered.read_bytes())
    data[-100] ^= 1
    altered.write_bytes(bytes(data))
    with pytest.raises(mi.errors.FileFormatError, match="SHA-256"):
        load_sepsis(str(altered))


@pytest.mark.slow
def test_the_script_fits_both_models_and_writes_its_tables(tmp_path):
    script = os.path.join(ROOT, "scripts", "reproduce_sepsis.py")
    done = subprocess.run(
        [sys.executable, script, "--stays", "60", "--draws", "10", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    report = (tmp_path / "sepsis.md").read_text()
    assert "60 simulated stays" in report and "Soft-choice (dynamic logit) maximum likelihood" in report
    assert (tmp_path / "sepsis_optimal_actions.csv").read_text().startswith("state,visits,sofa")
