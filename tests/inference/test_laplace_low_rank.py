"""The low-rank Laplace form: diag(D) + F Fᵀ against the dense precision, and its draws."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl.inference import PosteriorEvaluation


def _posterior(num_features=300, prior=None, seed=0):
    generator = torch.Generator().manual_seed(seed)
    base = random_mdp(6, 3, generator=generator)
    features = torch.rand(6, num_features, generator=generator, dtype=torch.float64)
    mdp = mi.TabularMDP(base.transitions, 0.9, features=features)
    weight = torch.randn(num_features, generator=generator, dtype=torch.float64) / math.sqrt(num_features)
    q = mi.OptimalQ(mdp)(mdp.linear_reward(weight))
    demos = mi.Demonstrations.sample(mdp, torch.softmax(3.0 * q, -1), 30, 10, generator)
    prior = mi.GaussianPrior(0.0, 0.5) if prior is None else prior
    return mi.LogPosterior(mi.LinearReward(mdp), prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.0))


@pytest.fixture(scope="module")
def fitted():
    posterior = _posterior()
    return posterior, mi.fit_map(posterior)


def test_many_features_keep_the_precision_low_rank_and_equal_to_the_dense_one(fitted):
    posterior, result = fitted
    gaussian = mi.laplace(posterior, result)
    assert gaussian.low_rank and gaussian.form.rank == 18  # S·A = 6 × 3 reward entries
    dense = -PosteriorEvaluation(posterior).hessian(gaussian.mean)
    torch.testing.assert_close(gaussian.precision, dense, rtol=1e-10, atol=1e-10)
    covariance = torch.linalg.inv(dense)
    torch.testing.assert_close(gaussian.covariance, covariance, rtol=1e-8, atol=1e-12)
    torch.testing.assert_close(gaussian.marginal_std(), covariance.diagonal().sqrt(), rtol=1e-10, atol=0)
    torch.testing.assert_close(gaussian.scale_tril @ gaussian.scale_tril.T, covariance, rtol=1e-8, atol=1e-12)


def test_low_rank_draws_have_the_covariance(fitted):
    posterior, result = fitted
    gaussian = mi.laplace(posterior, result)
    draws = gaussian.sample(40000, 0)
    centred = draws - gaussian.mean
    empirical = centred.T @ centred / draws.shape[0]
    covariance = gaussian.covariance
    # the Monte Carlo error of a covariance entry is √((Σ_ii Σ_jj + Σ_ij²)/n)
    scale = ((covariance.diagonal()[:, None] * covariance.diagonal()[None, :] + covariance**2) / draws.shape[0]).sqrt()
    assert float(((empirical - covariance).abs() / scale).max()) < 6
    assert float(((centred.mean(0)) / covariance.diagonal().sqrt() * math.sqrt(draws.shape[0])).abs().max()) < 6


def test_a_box_holds_coordinates_and_the_rest_stay_low_rank():
    posterior = _posterior(prior=mi.GaussianPrior(0.0, 0.5, -0.05, 0.05))
    gaussian = mi.laplace(posterior, mi.fit_map(posterior))
    held = int((~gaussian.free).sum())
    assert held > 0 and gaussian.low_rank and gaussian.precision.shape[0] == 300 - held
    dense = -PosteriorEvaluation(posterior).hessian(gaussian.mean)[gaussian.free][:, gaussian.free]
    torch.testing.assert_close(gaussian.precision, dense, rtol=1e-10, atol=1e-10)
    lower, upper = gaussian.credible_interval(0.9)
    assert bool((lower >= -0.05).all() and (upper <= 0.05).all())


def test_few_features_or_a_prior_without_curvature_keep_the_dense_form():
    few = _posterior(num_features=20)  # 20 < 2 × 18
    assert not mi.laplace(few, mi.fit_map(few)).low_rank
    from torch_mapirl.inference._laplace import _low_rank_form

    for prior in (mi.LaplacePrior(0.0, 0.5), mi.UniformPrior(-5.0, 5.0)):  # no curvature: D = 0
        flat = _posterior(prior=prior)
        evaluation = PosteriorEvaluation(flat)
        theta = torch.zeros(300, dtype=torch.float64)
        diagonal, factor = evaluation.precision_factors(theta)
        assert float(diagonal.abs().max()) == 0.0 and factor.shape == (300, 18)
        assert _low_rank_form(evaluation, theta, torch.ones(300, dtype=torch.bool)) is None
