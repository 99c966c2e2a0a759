"""ScaledReward: the expert's rationality β as a learned scale of the reward (β Q*(R) = Q*(βR))."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl.inference import PosteriorEvaluation


def _problem(beta_true=4.0, trajectories=40, seed=0):
    generator = torch.Generator().manual_seed(seed)
    mdp = random_mdp(6, 3, generator=generator, num_features=2)
    weight = torch.tensor([1.0, -0.7], dtype=torch.float64)
    q = mi.OptimalQ(mdp)(mdp.linear_reward(weight))
    demos = mi.Demonstrations.sample(mdp, torch.softmax(beta_true * q, -1), trajectories, 10, generator)
    return mdp, demos, weight


def test_the_scale_is_the_boltzmann_beta_in_value_and_gradient():
    mdp, demos, weight = _problem()
    base = mi.LinearReward(mdp, weight)
    model = mi.ScaledReward(mi.LinearReward(mdp, weight), beta=2.5)
    scaled = mi.BoltzmannLikelihood(mdp, demos, beta=1.0)(model())
    direct = mi.BoltzmannLikelihood(mdp, demos, beta=2.5)(base())
    assert float(scaled.detach()) == pytest.approx(float(direct.detach()), rel=1e-12)
    (grad_w,) = torch.autograd.grad(direct, base.weight)
    grads = torch.autograd.grad(scaled, [model.log_beta, model.base.weight])
    torch.testing.assert_close(grads[1], grad_w, rtol=1e-10, atol=1e-12)
    # d/d log β = β d/dβ, against a central difference of the direct likelihood in β
    step = 1e-6
    with torch.no_grad():
        plus = float(mi.BoltzmannLikelihood(mdp, demos, beta=2.5 * math.exp(step))(base()))
        minus = float(mi.BoltzmannLikelihood(mdp, demos, beta=2.5 * math.exp(-step))(base()))
    assert float(grads[0]) == pytest.approx((plus - minus) / (2 * step), rel=1e-6)
    assert model.beta == pytest.approx(2.5)
    assert list(dict(model.named_parameters())) == ["log_beta", "base.weight"]  # θ[0] = log β


def test_the_evaluation_path_and_gradcheck_agree_with_autograd_through_forward():
    mdp, demos, _ = _problem()
    model = mi.ScaledReward(mi.LinearReward(mdp), beta=1.5)
    prior = mi.GaussianPrior(loc=[math.log(2.0), 0.0, 0.0], scale=[1.0, 1.0, 1.0])
    posterior = mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.0))
    closed, generic = PosteriorEvaluation(posterior), PosteriorEvaluation(posterior, closed_forms=False)
    assert not closed.generic and generic.generic
    theta = torch.tensor([0.3, 0.8, -0.4], dtype=torch.float64)
    a, b = closed(theta), generic(theta)
    assert float(a.log_posterior) == pytest.approx(float(b.log_posterior), rel=1e-12)
    torch.testing.assert_close(a.gradient, b.gradient, rtol=1e-10, atol=1e-12)
    function = generic.function()
    assert torch.autograd.gradcheck(function, (theta.clone().requires_grad_(True),))


def test_a_step_in_beta_alone_is_a_region_cache_hit():
    mdp, demos, weight = _problem()
    model = mi.ScaledReward(mi.LinearReward(mdp, weight), beta=1.0)
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=1.0)
    likelihood(model())
    before = likelihood.optimal_q.cache_info()
    with torch.no_grad():
        model.log_beta.add_(0.7)
    likelihood(model())
    after = likelihood.optimal_q.cache_info()
    assert after.hits == before.hits + 1 and after.misses == before.misses


def test_the_laplace_posterior_of_beta_covers_the_expert_beta():
    mdp, demos, _ = _problem(beta_true=4.0, trajectories=300)
    model = mi.ScaledReward(mi.LinearReward(mdp))
    prior = mi.GaussianPrior(loc=[math.log(2.0), 0.0, 0.0], scale=[1.0, 1.0, 1.0])
    posterior = mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.0))
    gaussian = mi.laplace(posterior, mi.fit_map(posterior))
    mean, sd = float(gaussian.mean[0]), float(gaussian.covariance[0, 0].sqrt())
    assert abs(mean - math.log(4.0)) < 3 * sd, (math.exp(mean), sd)
    # narrower than the prior's spread of 1 in log β, but not much: β is identified only through
    # the prior on the weights' scale (βR and (cβ)(R/c) explain the data equally)
    assert sd < 1.0


def test_bad_scaled_rewards_name_the_rule():
    mdp = random_mdp(4, 2, num_features=2)
    with pytest.raises(mi.errors.ArgumentError, match="base must be a reward model"):
        mi.ScaledReward(lambda: torch.zeros(4))
    with pytest.raises(mi.errors.ArgumentError, match="base is a ScaledReward already"):
        mi.ScaledReward(mi.ScaledReward(mi.LinearReward(mdp)))
    for beta in (0.0, -1.0, float("nan"), float("inf"), True, "2"):
        with pytest.raises(mi.errors.ArgumentError, match="beta must be a (finite|real) number"):
            mi.ScaledReward(mi.LinearReward(mdp), beta=beta)
