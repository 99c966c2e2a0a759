"""Maximum-likelihood estimates with standard errors: observed information, sandwich, OPG."""

from __future__ import annotations

import math
import warnings

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp


def _choice_model(trajectories=150, seed=1):
    generator = torch.Generator().manual_seed(seed)
    base = random_mdp(6, 2, discount=0.9, generator=generator)
    features = torch.randn(6, 2, 2, generator=generator, dtype=torch.float64)
    mdp = mi.TabularMDP(base.transitions, 0.9, features=features)
    truth = torch.tensor([1.0, -0.5], dtype=torch.float64)
    probe = mi.SoftChoiceLikelihood(mdp, mi.Demonstrations.from_pairs([0], [0]))
    policy = probe.log_choice_probabilities(mdp.linear_reward(truth)).exp()
    demos = mi.Demonstrations.sample(mdp, policy, trajectories, 12, generator)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, mi.SoftChoiceLikelihood(mdp, demos))
    return posterior, mi.fit_map(posterior)


@pytest.fixture(scope="module")
def fitted():
    return _choice_model()


def test_observed_information_is_the_inverse_finite_difference_hessian(fitted):
    posterior, result = fitted
    estimates = mi.estimate(posterior, result)
    theta = estimates.theta

    def gradient(point):
        point = point.clone().requires_grad_(True)
        reward = posterior.likelihood.mdp.linear_reward(point)
        return torch.autograd.grad(posterior.likelihood(reward), point)[0]

    step = 1e-5
    columns = []
    for i in range(2):
        bump = torch.zeros(2, dtype=torch.float64)
        bump[i] = step
        columns.append((gradient(theta + bump) - gradient(theta - bump)) / (2 * step))
    hessian = torch.stack(columns, 1)
    torch.testing.assert_close(estimates.covariance, torch.linalg.inv(-(hessian + hessian.T) / 2), rtol=1e-5, atol=1e-9)
    assert estimates.num_observations == posterior.likelihood.demonstrations.total_steps
    assert estimates.log_likelihood == pytest.approx(result.log_posterior, rel=1e-12)


def test_opg_is_the_inverse_outer_product_of_per_choice_scores(fitted):
    posterior, result = fitted
    opg = mi.estimate(posterior, result, covariance="opg", cluster=None)
    point = result.weight.detach().reshape(-1).clone().requires_grad_(True)
    scores = _all_scores(posterior, point)  # one backward pass per choice: the brute-force second method
    assert opg.num_clusters == scores.shape[0]
    torch.testing.assert_close(torch.linalg.inv(opg.covariance), scores.T @ scores, rtol=1e-10, atol=1e-10)


def _all_scores(posterior, point):
    likelihood = posterior.likelihood
    demos = likelihood.demonstrations
    log_policy = likelihood.log_choice_probabilities(likelihood.mdp.linear_reward(point))
    pairs = list(zip(demos.states[demos.mask].tolist(), demos.actions[demos.mask].tolist(), strict=True))
    return torch.stack([torch.autograd.grad(log_policy[pair], point, retain_graph=True)[0] for pair in pairs])


def test_the_three_covariances_agree_when_the_model_is_right(fitted):
    posterior, result = fitted
    observed = mi.estimate(posterior, result).standard_errors
    for kind in ("robust", "opg"):
        other = mi.estimate(posterior, result, covariance=kind).standard_errors
        assert ((other / observed - 1).abs() < 0.25).all(), (kind, other, observed)


def test_the_sandwich_clusters_by_trajectory(fitted):
    posterior, result = fitted
    clustered = mi.estimate(posterior, result, covariance="robust")
    alone = mi.estimate(posterior, result, covariance="robust", cluster=None)
    assert clustered.num_clusters == len(posterior.likelihood.demonstrations)
    assert alone.num_clusters == posterior.likelihood.demonstrations.total_steps
    assert not torch.allclose(clustered.covariance, alone.covariance)


def test_summary_prints_like_an_estimation_package(fitted):
    posterior, result = fitted
    estimates = mi.estimate(posterior, result, names=("speed", "cost"))
    text = str(estimates)
    for piece in (
        "SoftChoiceLikelihood",
        "Log-likelihood:",
        "Observations:",
        "observed information",
        "P>|z|",
        "[0.025",
    ):
        assert piece in text
    lower, upper = estimates.confidence_interval(0.95)
    torch.testing.assert_close(upper - estimates.theta, 1.959963984540054 * estimates.standard_errors)
    assert f"{float(estimates.theta[0]):.4f}" in text and "speed" in text
    p = float(estimates.p_values[0])
    assert p == pytest.approx(math.erfc(abs(float(estimates.z_values[0])) / math.sqrt(2)))


def test_boltzmann_supports_robust_errors():
    generator = torch.Generator().manual_seed(0)
    mdp = random_mdp(6, 3, generator=generator, num_features=2)
    noisy = torch.full((6, 3), 1 / 3, dtype=torch.float64)
    demos = mi.Demonstrations.sample(mdp, noisy, 30, 10, generator)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, demos))
    result = mi.fit_map(posterior)
    laplace_errors = mi.estimate(posterior, result)
    assert laplace_errors.covariance_type == "Laplace posterior"
    with pytest.raises(mi.errors.ArgumentError, match="maximum-likelihood covariances: use prior=None"):
        mi.estimate(posterior, result, covariance="robust")


def test_bad_requests_name_the_rule(fitted):
    posterior, result = fitted
    with pytest.raises(mi.errors.ArgumentError, match="covariance must be one of"):
        mi.estimate(posterior, result, covariance="hc3")
    with pytest.raises(mi.errors.ArgumentError, match="cluster must be 'unit', 'trajectory' or None"):
        mi.estimate(posterior, result, cluster="bus")
    with pytest.raises(mi.errors.ArgumentError, match="names must hold 2 names"):
        mi.estimate(posterior, result, names=("a",))
    with pytest.raises(mi.errors.ArgumentError, match="level must be a number in"):
        mi.estimate(posterior, result).confidence_interval(1.5)
    likelihood = posterior.likelihood
    mean = mi.SoftChoiceLikelihood(likelihood.mdp, likelihood.demonstrations, aggregate="mean")
    with pytest.raises(mi.errors.ArgumentError, match="aggregate='sum'"):
        mi.estimate(mi.LogPosterior(posterior.reward_model, None, mean), result)
    maxent = mi.MaxEntLikelihood(likelihood.mdp, likelihood.demonstrations)
    flat_maxent = mi.LogPosterior(mi.LinearReward(likelihood.mdp), mi.GaussianPrior(0.0, 1.0), maxent)
    with pytest.raises(mi.errors.ArgumentError, match="MaxEntLikelihood does not have"):
        mi.estimate(mi.LogPosterior(flat_maxent.reward_model, None, maxent), covariance="robust")


@pytest.mark.parametrize("kind", ["value", "game"])
def test_fit_map_refuses_a_flat_prior_for_scale_free_likelihoods(kind):
    mdp = random_mdp(5, 2, num_features=2)
    demos = mi.Demonstrations(torch.tensor([[0, 1, 2]]), torch.tensor([[0, 1, 0]]))
    likelihood = (mi.ValueLikelihood if kind == "value" else mi.GameLikelihood)(mdp, demos)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, likelihood)
    with pytest.raises(mi.errors.ArgumentError, match="no maximum likelihood estimate under a flat prior"):
        mi.fit_map(posterior)


def test_a_fit_without_a_maximum_has_no_standard_errors():
    mdp = random_mdp(4, 2, num_features=2)
    demos = mi.Demonstrations(torch.tensor([[0, 1, 2, 3]]), torch.tensor([[0, 0, 0, 0]]))
    posterior = mi.LogPosterior(mi.TabularReward(4, 2), None, mi.SoftChoiceLikelihood(mdp, demos))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = mi.fit_map(posterior, max_steps=200)
    assert result.status == mi.MAPStatus.NO_MAXIMUM
    with pytest.raises(mi.errors.ArgumentError, match="found no maximum"):
        mi.estimate(posterior, result)
    with pytest.raises(mi.errors.ArgumentError, match="pass TabularReward\\(mdp.num_states\\)"):
        mi.TabularReward(mdp)
