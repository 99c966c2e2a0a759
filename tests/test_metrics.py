"""The paper's metrics, always scored against the true reward."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs


def test_reward_error_is_the_euclidean_norm():
    assert mi.metrics.reward_error(torch.tensor([1.0, 2.0]), torch.tensor([4.0, 6.0])) == 5.0
    with pytest.raises(mi.errors.ArgumentError, match=r"same shape; got \(2,\) and \(3,\)"):
        mi.metrics.reward_error(torch.zeros(2), torch.zeros(3))


def test_value_loss_on_the_gridworld(generator):
    mdp = envs.gridworld_mdp(8, 2)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    truth = mdp.linear_reward(weight)
    assert abs(mi.metrics.value_loss(mdp, truth, truth)) < 1e-10
    # positive rescaling and constant shifts keep the optimal policy, so nothing is lost
    assert abs(mi.metrics.value_loss(mdp, truth, 3.0 * truth + 0.5)) < 1e-10
    worst = mi.metrics.value_loss(mdp, truth, -truth)
    optimal = float(mdp.initial @ mi.mdp.policy_iteration(mdp, truth).values)
    anti = mi.mdp.policy_iteration(mdp, -truth).policy
    expected = optimal - float(mdp.initial @ mi.mdp.policy_evaluation(mdp, truth, anti))
    assert worst > 0.1 and abs(worst - expected) < 1e-10
    assert abs(mi.metrics.value_loss(mdp, truth, -truth, true_value=optimal) - worst) < 1e-12


def test_policy_disagreement(generator):
    mdp = envs.chain_mdp()
    truth = torch.tensor(envs.CHAIN_TRUE_REWARD)
    assert mi.metrics.policy_disagreement(mdp, truth, truth) == 0.0
    # a reward that prefers jumping back to s1 everywhere disagrees in every state
    assert mi.metrics.policy_disagreement(mdp, truth, torch.tensor([1.0, 0, 0, 0, 0])) == 1.0
    # a constant reward ties both actions everywhere: every argmax set differs from {a1}
    assert mi.metrics.policy_disagreement(mdp, truth, torch.ones(5)) == 1.0


def test_learned_ties_break_to_the_lowest_action():
    mdp = envs.chain_mdp()
    assert mi.metrics.optimal_policy(mdp, torch.zeros(5)).tolist() == [0] * 5
