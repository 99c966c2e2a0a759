"""The Laplace approximation: exact on a Gaussian posterior, the exact Hessian elsewhere, the box."""

from __future__ import annotations

import dataclasses
import functools

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl.inference import log_posterior_function


def _taken_as_a_mode(result):
    """``result`` marked certified, to test the Hessian at a chosen interior point.

    ``laplace`` refuses uncertified results (tests/fitting/test_kinks.py); these tests want the exact
    Hessian at a point well inside one optimality region, which a MAP need not be.
    """
    certified = dataclasses.replace(result.stationarity, certified=True)
    return dataclasses.replace(result, stationarity=certified)


def _problem(generator, prior, *, beta=2.0, features=4):
    mdp = random_mdp(6, 3, discount=0.9, generator=generator, num_features=features)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(features, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=6, horizon=8, generator=generator)
    return mdp, mi.LogPosterior(mi.LinearReward(mdp.features), prior, mi.BoltzmannLikelihood(mdp, demos, beta=beta))


def test_gaussian_posterior_gives_its_exact_covariance(generator):
    scale = torch.tensor([0.5, 2.0])
    _, posterior = _problem(
        generator, mi.GaussianPrior(loc=torch.tensor([0.3, -1.0]), scale=scale), beta=1e-12, features=2
    )
    approximation = mi.laplace(posterior)
    torch.testing.assert_close(approximation.mean, torch.tensor([0.3, -1.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(approximation.covariance, torch.diag(scale**2), atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(approximation.marginal_std(), scale, atol=1e-6, rtol=1e-6)
    assert isinstance(approximation.distribution, torch.distributions.MultivariateNormal)


def test_precision_is_the_negative_hessian_of_the_log_posterior(generator):
    # MAPs of piecewise-smooth posteriors often sit on region boundaries, where differences
    # straddle two regions; the Hessian is checked at a point well inside one region
    mdp, posterior = _problem(generator, mi.GaussianPrior(loc=0.0, scale=1.0))
    with torch.no_grad():
        posterior.reward_model.weight.copy_(torch.randn(4, generator=generator) * 0.5)
    result = _taken_as_a_mode(mi.fit_map(posterior, max_steps=0))
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(result.weight)).policy
    for step in 1e-4 * torch.eye(4):
        for sign in (1, -1):
            assert torch.equal(
                mi.mdp.policy_iteration(mdp, mdp.linear_reward(result.weight + sign * step)).policy, policy
            )
    approximation = mi.laplace(posterior, result)
    function = log_posterior_function(posterior)
    theta, eps = result.weight.detach(), 1e-5

    def gradient(point):
        point = point.detach().requires_grad_()
        return torch.autograd.grad(function(point), point)[0]

    rows = [(gradient(theta + eps * e) - gradient(theta - eps * e)) / (2 * eps) for e in torch.eye(4)]
    torch.testing.assert_close(approximation.precision, -torch.stack(rows), rtol=1e-4, atol=1e-6)
    torch.linalg.cholesky(approximation.covariance)  # positive definite


def test_a_map_on_the_box_holds_those_coordinates(generator):
    _, posterior = _problem(generator, mi.GaussianPrior(loc=0.0, scale=1.0, low=-0.2, high=0.2), beta=20.0)
    result = mi.fit_map(posterior)
    approximation = mi.laplace(posterior, result)
    on_box = result.weight.abs() >= 0.2 - 1e-12
    assert bool(on_box.any()), "the test needs a MAP on the box"
    assert torch.equal(approximation.free, ~on_box)
    assert bool((approximation.covariance[on_box] == 0).all())
    draws = approximation.sample(500, torch.Generator().manual_seed(0))
    assert draws.shape == (500, 4) and bool((draws.abs() <= 0.2).all())
    assert torch.equal(draws[:, on_box], result.weight[on_box].expand(500, -1))
    low, high = approximation.credible_interval(0.9)
    narrow_low, narrow_high = approximation.credible_interval(0.5)
    assert bool((low >= -0.2).all() and (high <= 0.2).all())
    assert bool((narrow_low >= low - 1e-12).all() and (narrow_high <= high + 1e-12).all())


def test_samples_are_seeded(generator):
    _, posterior = _problem(generator, mi.GaussianPrior(loc=0.0, scale=1.0))
    approximation = mi.laplace(posterior)
    first = approximation.sample(50, torch.Generator().manual_seed(3))
    assert torch.equal(first, approximation.sample(50, torch.Generator().manual_seed(3)))
    covariance = torch.cov(approximation.sample(20000, torch.Generator().manual_seed(4)).T)
    torch.testing.assert_close(covariance, approximation.covariance, rtol=0.1, atol=0.02)


def test_a_shift_invariant_posterior_is_not_positive_definite(generator):
    # a tabular state reward under a flat box prior: the Boltzmann likelihood ignores R + c
    mdp = random_mdp(5, 2, discount=0.9, generator=generator)
    policy = mi.mdp.policy_iteration(mdp, torch.randn(5, generator=generator)).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=4, horizon=6, generator=generator)
    model = mi.TabularReward(5)
    posterior = mi.LogPosterior(model, mi.UniformPrior(-1.0, 1.0), mi.BoltzmannLikelihood(mdp, demos, beta=0.5))
    with torch.no_grad():
        model.weight.copy_(torch.randn(5, generator=generator) * 0.2)
    result = _taken_as_a_mode(mi.fit_map(posterior, max_steps=0))  # an interior point: every coordinate free
    with pytest.raises(mi.errors.NotPositiveDefiniteError, match="smallest eigenvalue"):
        mi.laplace(posterior, result)


def test_bad_arguments_are_named(generator):
    _, posterior = _problem(generator, mi.GaussianPrior(loc=0.0, scale=1.0))
    approximation = mi.laplace(posterior)
    with pytest.raises(mi.errors.ArgumentError, match="level must be a number in \\(0, 1\\)"):
        approximation.credible_interval(1.5)
    with pytest.raises(mi.errors.ArgumentError, match="num_samples must be an int >= 1; got 0"):
        approximation.sample(0)


def test_the_closed_form_hessian_gives_the_autograd_precision(generator, monkeypatch):
    from torch_mapirl import envs
    from torch_mapirl.inference import _laplace

    mdp = envs.gridworld_mdp(6, 2)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    demos = mi.Demonstrations.sample(mdp, mi.policy_iteration(mdp, mdp.linear_reward(weight)).policy, 6, 20, generator)
    posterior = mi.LogPosterior(
        mi.LinearReward(mdp, torch.zeros(mdp.num_features)),
        mi.GaussianPrior(0.0, 0.5, -2.0, 2.0),
        mi.BoltzmannLikelihood(mdp, demos, beta=10.0),
    )
    result = mi.fit_map(posterior)
    closed = mi.laplace(posterior, result)
    autograd = functools.partial(PosteriorEvaluation, closed_forms=False)
    monkeypatch.setattr(_laplace, "PosteriorEvaluation", autograd)  # autograd's Hessian
    generic = mi.laplace(posterior, result)
    assert torch.equal(closed.free, generic.free)
    scale = float(generic.precision.abs().max())
    torch.testing.assert_close(closed.precision, generic.precision, rtol=1e-10, atol=1e-11 * scale)
