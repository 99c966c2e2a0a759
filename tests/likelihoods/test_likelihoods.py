"""Every likelihood: value, gradient against finite differences, stability, and bad input."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs


@pytest.fixture(scope="module")
def problem():
    generator = torch.Generator().manual_seed(11)
    mdp = envs.gridworld_mdp(8, 2)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    truth = mdp.linear_reward(weight)
    policy = mi.mdp.policy_iteration(mdp, truth).policy
    demos = mi.Demonstrations.sample(mdp, policy, 8, 30, generator)
    return mdp, demos, weight


LIKELIHOODS = {
    "boltzmann": lambda mdp, demos: mi.BoltzmannLikelihood(mdp, demos, beta=5.0),
    "maxent": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=2.0),
    "maxent_infinite": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, horizon="infinite"),
    "maxent_fixed": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, horizon=7),
    "policy_matching": lambda mdp, demos: mi.PolicyMatchingLikelihood(mdp, demos, beta=3.0, policy_beta=2.0),
    "value_q1": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=2.0),
    "value_q2": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, power=2),
}


@pytest.mark.parametrize("name", sorted(LIKELIHOODS))
def test_gradient_matches_finite_differences(problem, name):
    mdp, demos, weight = problem
    likelihood = LIKELIHOODS[name](mdp, demos)
    model = mi.LinearReward(mdp, weight + 0.03)
    value = likelihood(model())
    value.backward()
    grad = model.weight.grad.clone()
    eps = 1e-6
    numeric = torch.zeros_like(grad)
    with torch.no_grad():
        for i in range(grad.numel()):
            up, down = weight + 0.03, weight + 0.03
            up, down = up.clone(), down.clone()
            up[i] += eps
            down[i] -= eps
            numeric[i] = (likelihood(mdp.linear_reward(up)) - likelihood(mdp.linear_reward(down))) / (2 * eps)
    torch.testing.assert_close(grad, numeric, atol=1e-5, rtol=1e-6)
    assert value.dim() == 0


@pytest.mark.parametrize("name", sorted(LIKELIHOODS))
def test_gradcheck_state_action_reward(problem, name):
    mdp, demos, weight = problem
    likelihood = LIKELIHOODS[name](mdp, demos)
    reward = mdp.linear_reward(weight)[:, None].repeat(1, 4) + 0.01 * torch.arange(4.0)
    reward.requires_grad_()
    assert torch.autograd.gradcheck(likelihood, (reward,))


def test_boltzmann_value_is_eq_4(problem):
    mdp, demos, weight = problem
    reward = mdp.linear_reward(weight)
    q = mi.mdp.policy_iteration(mdp, reward).q
    counts = demos.counts(mdp)
    expected = (counts * (5.0 * q - torch.logsumexp(5.0 * q, -1, keepdim=True))).sum()
    torch.testing.assert_close(mi.BoltzmannLikelihood(mdp, demos, beta=5.0)(reward), expected)


def test_boltzmann_is_stable_for_large_beta_and_negative_rewards(problem):
    mdp, demos, weight = problem
    reward = -50.0 + 10 * mdp.linear_reward(weight)
    reward.requires_grad_()
    value = mi.BoltzmannLikelihood(mdp, demos, beta=1e4)(reward)
    value.backward()
    assert torch.isfinite(value) and torch.isfinite(reward.grad).all()


def test_maxent_expected_occupancy_totals(problem):
    mdp, demos, weight = problem
    reward = mdp.linear_reward(weight)
    matched = mi.MaxEntLikelihood(mdp, demos).expected_occupancy(reward)
    horizon = 30
    torch.testing.assert_close(matched.sum(), torch.tensor((1 - 0.99**horizon) / 0.01))
    torch.testing.assert_close(matched.sum(), demos.occupancy(mdp).sum())
    infinite = mi.MaxEntLikelihood(mdp, demos, horizon="infinite").expected_occupancy(reward)
    torch.testing.assert_close(infinite.sum(), torch.tensor(100.0))


def test_maxent_gradient_is_empirical_minus_expected(problem):
    mdp, demos, weight = problem
    model = mi.LinearReward(mdp, weight)
    likelihood = mi.MaxEntLikelihood(mdp, demos, aggregate="mean")  # per trajectory: μ̂_E − Φᵀ D_sa
    likelihood(model()).backward()
    expected = demos.feature_expectations(mdp) - mdp.feature_expectations(likelihood.expected_occupancy(model()))
    torch.testing.assert_close(model.weight.grad, expected)


def test_policy_matching_is_zero_when_policies_match(problem):
    mdp, demos, weight = problem
    likelihood = mi.PolicyMatchingLikelihood(mdp, demos)
    value = likelihood(mdp.linear_reward(weight))
    assert value <= 0
    # a very peaked Boltzmann policy of the true reward matches the deterministic expert
    sharp = mi.PolicyMatchingLikelihood(mdp, demos, policy_beta=1e4)
    assert abs(float(sharp(mdp.linear_reward(weight)))) < abs(float(value))


def test_value_gap_is_nonpositive_and_slack_powers(problem):
    mdp, demos, weight = problem
    reward = mdp.linear_reward(weight)
    gap = mi.ValueLikelihood(mdp, demos).value_gap(reward)
    assert gap <= 0
    per_trajectory = {"aggregate": "mean"}
    torch.testing.assert_close(mi.ValueLikelihood(mdp, demos, beta=2.0, **per_trajectory)(reward), 2.0 * gap)
    torch.testing.assert_close(mi.ValueLikelihood(mdp, demos, power=2, **per_trajectory)(reward), -gap * gap)
    summed = mi.ValueLikelihood(mdp, demos, beta=2.0)(reward)  # the default counts the M trajectories
    torch.testing.assert_close(summed, 2.0 * gap * len(demos))


def test_game_value_and_zero_gradient(problem):
    mdp, demos, weight = problem
    model = mi.LinearReward(mdp, weight)
    likelihood = mi.GameLikelihood(mdp, demos, aggregate="mean")  # the game value itself
    value = likelihood(model())
    value.backward()
    assert bool((model.weight.grad == 0).all())
    policy = mi.mdp.policy_iteration(mdp, model()).policy
    occupancy = mi.mdp.state_action_occupancy(mdp, policy)
    expected = (mdp.feature_expectations(occupancy) - demos.feature_expectations(mdp)).min()
    torch.testing.assert_close(value.detach(), expected)


def test_batched_rewards(problem):
    mdp, demos, weight = problem
    rewards = torch.stack([mdp.linear_reward(weight), mdp.linear_reward(-weight)])
    for name, make in LIKELIHOODS.items():
        likelihood = make(mdp, demos)
        batch = likelihood(rewards)
        assert batch.shape == (2,), name
        torch.testing.assert_close(batch[1], likelihood(rewards[1]))


def test_likelihoods_share_an_optimal_q(problem):
    mdp, demos, weight = problem
    shared = mi.OptimalQ(mdp)
    a = mi.BoltzmannLikelihood(mdp, demos, optimal_q=shared)
    b = mi.PolicyMatchingLikelihood(mdp, demos, optimal_q=shared)
    a(mdp.linear_reward(weight))
    b(mdp.linear_reward(weight))
    assert shared.cache_info().hits == 1 and a.cache_info() == b.cache_info()
    assert mi.MaxEntLikelihood(mdp, demos).cache_info() is None


def test_bad_arguments(problem):
    mdp, demos, _ = problem
    with pytest.raises(mi.errors.ArgumentError, match="beta must be a finite number > 0; got 0.0"):
        mi.BoltzmannLikelihood(mdp, demos, beta=0.0)
    with pytest.raises(mi.errors.ArgumentError, match="beta must be a finite number > 0; got inf"):
        mi.BoltzmannLikelihood(mdp, demos, beta=float("inf"))
    with pytest.raises(mi.errors.ArgumentError, match="policy_beta must be a real number; got str"):
        mi.PolicyMatchingLikelihood(mdp, demos, policy_beta="1")
    with pytest.raises(mi.errors.ArgumentError, match="power must be 1 or 2; got 3"):
        mi.ValueLikelihood(mdp, demos, power=3)
    with pytest.raises(mi.errors.ArgumentError, match="horizon must be 'match_data', 'infinite' or a positive int"):
        mi.MaxEntLikelihood(mdp, demos, horizon=0)
    with pytest.raises(mi.errors.ArgumentError, match="GameLikelihood needs an MDP with features"):
        mi.GameLikelihood(mi.TabularMDP(envs.chain_mdp().transitions, 0.9), mi.Demonstrations([[0]], [[0]]))
    outside = mi.Demonstrations([[0, 64]], [[0, 1]])
    with pytest.raises(mi.errors.DemonstrationError, match=r"states\[0, 1\] = 64 is outside \[0, 64\)"):
        mi.BoltzmannLikelihood(mdp, outside)
    with pytest.raises(mi.errors.ArgumentError, match="optimal_q was built for a different MDP"):
        mi.BoltzmannLikelihood(mdp, demos, optimal_q=mi.OptimalQ(envs.gridworld_mdp(8, 2)))
    with pytest.raises(mi.errors.ArgumentError, match=r"reward must have shape \(\.\.\., 64\)"):
        mi.BoltzmannLikelihood(mdp, demos)(torch.ones(63))
