"""Likelihoods count the data: doubling the demonstrations doubles every log likelihood.

A posterior ``p(θ | X) ∝ p(θ) Π_n p(x_n | θ)`` concentrates like 1/√N only if the log likelihood
is a sum over the data. ``aggregate="sum"`` (the default) is that sum for all five likelihoods;
``aggregate="mean"`` keeps each formula's own normalization (the paper's Table 2 calibration).
"""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp

LIKELIHOODS = {
    "boltzmann": mi.BoltzmannLikelihood,
    "maxent": mi.MaxEntLikelihood,
    "policy_matching": mi.PolicyMatchingLikelihood,
    "value": mi.ValueLikelihood,
    "game": mi.GameLikelihood,
}


def _problem(seed=0, trajectories=6):
    generator = torch.Generator().manual_seed(seed)
    mdp = random_mdp(8, 3, generator=generator, num_features=3)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(3, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, trajectories, 10, generator)
    return mdp, demos, torch.randn(3, generator=generator)


def _doubled(demos):
    return mi.Demonstrations(torch.cat([demos.states, demos.states]), torch.cat([demos.actions, demos.actions]))


@pytest.mark.parametrize("name", sorted(LIKELIHOODS))
def test_doubling_the_data_doubles_the_log_likelihood(name):
    mdp, demos, weight = _problem()
    reward = mdp.linear_reward(weight)
    once = float(LIKELIHOODS[name](mdp, demos, beta=2.0)(reward))
    twice = float(LIKELIHOODS[name](mdp, _doubled(demos), beta=2.0)(reward))
    assert twice == pytest.approx(2.0 * once, rel=1e-12)
    assert once != 0.0


@pytest.mark.parametrize("name", sorted(LIKELIHOODS))
def test_mean_is_the_sum_over_the_formulas_own_count(name):
    mdp, demos, weight = _problem(1)
    reward = mdp.linear_reward(weight)
    total = LIKELIHOODS[name](mdp, demos, beta=2.0)
    mean = LIKELIHOODS[name](mdp, demos, beta=2.0, aggregate="mean")
    assert float(mean(reward)) * total.data_count() == pytest.approx(float(total(reward)), rel=1e-12)
    # the mean does not grow with the data
    doubled = LIKELIHOODS[name](mdp, _doubled(demos), beta=2.0, aggregate="mean")
    assert float(doubled(reward)) == pytest.approx(float(mean(reward)), rel=1e-12)


def test_the_counts_each_formula_normalizes_by():
    mdp, demos, _ = _problem(trajectories=5)
    assert mi.MaxEntLikelihood(mdp, demos).data_count() == 5
    assert mi.PolicyMatchingLikelihood(mdp, demos).data_count() == demos.total_steps == 50
    assert mi.BoltzmannLikelihood(mdp, demos).data_count() == 5


@pytest.mark.parametrize("name", ["boltzmann", "maxent", "policy_matching"])
def test_the_laplace_spread_shrinks_like_one_over_root_n(name):
    """With a weak prior, four times the data halves the Laplace standard deviations."""
    generator = torch.Generator().manual_seed(2)
    mdp = random_mdp(8, 3, generator=generator, num_features=3)
    # a noisy expert (softmax of Q*), so that no finite reward explains the data perfectly and
    # the MAP sits where the likelihood curves, not off at infinity
    q = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(3, generator=generator))).q
    demos = mi.Demonstrations.sample(mdp, torch.softmax(2.0 * q, dim=-1), 8, 10, generator)
    quadrupled = _doubled(_doubled(demos))
    stds = []
    for data in (demos, quadrupled):
        likelihood = LIKELIHOODS[name](mdp, data, beta=1.0)
        posterior = mi.LogPosterior(mi.LinearReward(mdp), mi.GaussianPrior(0.0, 100.0), likelihood)
        result = mi.fit_map(posterior, max_steps=300)
        assert result.certified
        stds.append(mi.laplace(posterior, result).marginal_std())
    ratio = stds[1] / stds[0]
    # 0.5 within 10%: the Hessian is the MAP's own region's, and the two MAPs (1e-2 apart) may
    # sit in neighbouring regions (Boltzmann: 0.465, 0.511, 0.514; the others 0.500–0.501).
    # Without counting the data the ratio would be 1.
    torch.testing.assert_close(ratio, torch.full_like(ratio, 0.5), rtol=0.1, atol=0)


def test_aggregate_is_checked():
    mdp, demos, _ = _problem()
    with pytest.raises(mi.errors.ArgumentError, match=r"aggregate must be one of \('sum', 'mean'\); got 'avg'"):
        mi.MaxEntLikelihood(mdp, demos, aggregate="avg")
