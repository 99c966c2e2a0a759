"""Elliptical slice sampling: exact on known answers and quadrature, seeded, thinned, and it says when it crawls."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from mapirl_paper.problems import build_posterior, make_problem
from tests.helpers import chain_quadrature_moments, random_mdp
from torch_mapirl.inference._diagnostics import sampler_problems
from torch_mapirl.inference._elliptical import ReferenceGaussian, elliptical_chain, reference_gaussian

pytest.importorskip("pyro")


def _flat_posterior(prior, features=2):
    """A posterior equal to its prior up to ~1e-12 (β = 1e-12)."""
    generator = torch.Generator().manual_seed(0)
    mdp = random_mdp(6, 3, discount=0.9, generator=generator, num_features=features)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(features, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=3, horizon=5, generator=generator)
    return mi.LogPosterior(mi.LinearReward(mdp.features), prior, mi.BoltzmannLikelihood(mdp, demos, beta=1e-12))


def _sample(posterior, draws, seed=0, *, blocks=None, thinning=1, start="laplace", **options):
    kernel = mi.inference.EllipticalSlice(blocks=blocks, thinning=thinning, start=start)
    settings = {"warmup_steps": 50, "num_chains": 2, "progress": False, "warn": False, "kernel": kernel}
    return mi.sample_posterior(posterior, draws, generator=seed, **(settings | options))


def _within(samples, exact, sd, errors=4.0):
    return bool(((samples.mean - exact).abs() <= errors * sd / samples.ess("mean").sqrt()).all())


def test_a_gaussian_target_equal_to_its_reference_accepts_every_first_proposal():
    reference = ReferenceGaussian(torch.tensor([1.0, -2.0], dtype=torch.float64), torch.tensor([0.5, 2.0]).double())
    draws, statistics = elliptical_chain(
        reference.log_density,  # L(u) = 1: the slice always holds the first point on the ellipse
        reference,
        torch.zeros(2, dtype=torch.float64),
        warmup_steps=10,
        num_samples=4000,
        thinning=1,
        generator=torch.Generator().manual_seed(0),
    )
    assert statistics.evaluations == pytest.approx(1.0, abs=1e-3)  # the start's own evaluation only adds 1/4010
    torch.testing.assert_close(draws.mean(0), reference.mean, atol=0.1, rtol=0)
    torch.testing.assert_close(draws.std(0), reference.std, atol=0.1, rtol=0)


@pytest.mark.parametrize(
    ("prior", "mean", "sd"),
    [
        (mi.GaussianPrior(loc=0.3, scale=0.5), 0.3, 0.5),
        (mi.UniformPrior(-1.0, 2.0), 0.5, math.sqrt(0.75)),
        # a Laplace on [-1, 1]: symmetric, variance 2b²(1 − (1 + c + c²/2)e^-c)/(1 − e^-c) with c = 1/b
        (mi.LaplacePrior(loc=0.0, scale=0.4, low=-1.0, high=1.0), 0.0, None),
    ],
    ids=["gaussian", "box", "boxed-laplace"],
)
def test_a_flat_likelihood_gives_back_the_prior(prior, mean, sd):
    if sd is None:
        b, c = 0.4, 2.5
        sd = math.sqrt(2 * b * b * (1 - (1 + c + c * c / 2) * math.exp(-c)) / (1 - math.exp(-c)))
    samples = _sample(_flat_posterior(prior), 600)
    assert samples.kernel == "elliptical" and samples.samples.shape == (2, 600, 2)
    assert _within(samples, mean, sd), (samples.mean, mean)
    torch.testing.assert_close(samples.std, torch.full((2,), sd, dtype=torch.float64), atol=0.12 * sd, rtol=0)
    if prior.bounds is not None:
        low, high = (float(b) for b in prior.bounds)
        assert bool((samples.samples >= low).all() and (samples.samples <= high).all())


def test_the_reference_is_the_prior_itself_when_it_is_an_unbounded_gaussian():
    generator = torch.Generator().manual_seed(0)
    exact = reference_gaussian(mi.GaussianPrior(0.5, 2.0), 3, torch.float64, generator)
    assert torch.equal(exact.mean, torch.full((3,), 0.5, dtype=torch.float64))
    assert torch.equal(exact.std, torch.full((3,), 2.0, dtype=torch.float64))
    exact = reference_gaussian(mi.GaussianPrior(0.5, 2.0), 3, torch.float64, generator)
    matched = reference_gaussian(mi.UniformPrior(0.0, 1.0), 3, torch.float64, generator)  # sd 1/√12
    torch.testing.assert_close(matched.std, torch.full((3,), 12**-0.5, dtype=torch.float64), atol=0.01, rtol=0)
    torch.testing.assert_close(matched.mean, torch.full((3,), 0.5, dtype=torch.float64), atol=0.02, rtol=0)


@pytest.mark.slow
def test_chain_mean_matches_quadrature():
    exact, sd = chain_quadrature_moments()
    posterior = build_posterior(make_problem("chain"), "boltzmann", "gaussian", beta=1.1)
    samples = _sample(posterior, 1000, num_chains=4, warmup_steps=100)
    assert _within(samples, exact, sd), (samples.mean, exact)
    torch.testing.assert_close(samples.std, sd, rtol=0.15, atol=0)
    assert float(samples.rhat().max()) < 1.02 and samples.problems() == []


def test_thinning_keeps_every_kth_iteration_of_the_same_chain():
    posterior = _flat_posterior(mi.GaussianPrior(0.0, 1.0))
    thinned = _sample(posterior, 20, seed=3, thinning=3, num_chains=1)
    every = _sample(posterior, 60, seed=3, num_chains=1)
    assert torch.equal(thinned.samples[0], every.samples[0, 2::3])
    assert thinned.extra["thinning"] == 3


def test_same_seed_same_draws_in_this_process_and_in_workers_and_global_rng_untouched():
    posterior = _flat_posterior(mi.GaussianPrior(0.0, 1.0))
    state = torch.random.get_rng_state()
    here = _sample(posterior, 30, seed=5, warmup_steps=10, blocks=2)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert torch.equal(here.samples, _sample(posterior, 30, seed=5, warmup_steps=10, processes=2, blocks=2).samples)
    assert not torch.equal(here.samples, _sample(posterior, 30, seed=6, warmup_steps=10).samples)


def test_a_posterior_far_narrower_than_the_prior_is_named():
    draws = torch.randn(2, 500, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    text = " | ".join(sampler_problems(draws, slice_evaluations=25.0))
    assert "elliptical slice sampling took 25.0 log-density evaluations per slice update (> 12)" in text
    assert sampler_problems(draws, slice_evaluations=4.0) == []
    step = " | ".join(sampler_problems(draws, step_size=torch.tensor([1e-5, 0.3])))
    assert "kernel=EllipticalSlice()" in step  # the collapsed step size points at the sampler without one


def test_progress_lines_of_a_kernel_without_a_step_size_leave_it_out():
    from torch_mapirl.inference._progress_lines import ProgressLines

    line = ProgressLines(0, 2, 10, 10).line("Warmup", 4, math.nan, 5.0)
    assert line.startswith("sample_posterior: chain 1/2, warm-up 5/10, 5 s so far") and "step size" not in line


def test_thinning_and_start_are_checked_when_the_kernel_is_made():
    with pytest.raises(mi.errors.ArgumentError, match="thinning"):
        mi.inference.EllipticalSlice(thinning=0)
    with pytest.raises(mi.errors.ArgumentError, match=r"start must be one of \('laplace', 'prior'\); got 'mode'"):
        mi.inference.EllipticalSlice(start="mode")


def test_prior_starts_skip_the_mode_search_and_sample_the_same_target(monkeypatch):
    # a flat likelihood: the posterior is the prior, N(0.3, 0.5²) per coordinate
    posterior = _flat_posterior(mi.GaussianPrior(loc=0.3, scale=0.5))
    calls = []
    search = mi.inference._mcmc.whitened_potential
    monkeypatch.setattr(mi.inference._mcmc, "whitened_potential", lambda *a: calls.append(1) or search(*a))
    samples = _sample(posterior, 1500, start="prior", warmup_steps=20)
    assert calls == []  # no mode search and no Hessian before the chains
    assert samples.extra["start"] == "prior" and not samples.extra["whitened"]
    assert _within(samples, torch.tensor(0.3, dtype=torch.float64), 0.5)
    _sample(posterior, 5, warmup_steps=0)
    assert calls == [1]  # the Laplace start searches the mode


def test_a_prior_with_heavier_tails_than_a_gaussian_and_no_box_is_refused():
    # the ratio of a Laplace to any Gaussian reference grows without bound: moves back from the tails fail
    with pytest.raises(mi.errors.ArgumentError, match="needs a GaussianPrior without bounds or a prior with a box"):
        _sample(_flat_posterior(mi.LaplacePrior(0.0, 1.0)), 5)


def _correlated_gaussian_case(d=4):
    """A N(0, I) reference times a Gaussian likelihood with dense covariance: the exact posterior."""
    generator = torch.Generator().manual_seed(1)
    factor = torch.randn(d, d, generator=generator, dtype=torch.float64)
    covariance = factor @ factor.T / d + 0.3 * torch.eye(d, dtype=torch.float64)
    centre = torch.randn(d, generator=generator, dtype=torch.float64)
    precision = torch.linalg.inv(covariance)
    reference = ReferenceGaussian(torch.zeros(d, dtype=torch.float64), torch.ones(d, dtype=torch.float64))

    def log_density(theta):
        gap = theta - centre
        return -0.5 * float(gap @ precision @ gap) + reference.log_density(theta)

    exact_covariance = torch.linalg.inv(torch.eye(d, dtype=torch.float64) + precision)
    return log_density, reference, exact_covariance @ precision @ centre, exact_covariance


@pytest.mark.parametrize("blocks", [2, [[0, 2], [3], [1]]], ids=["random-blocks", "fixed-partition"])
def test_block_sweeps_are_exact_on_a_correlated_gaussian(blocks):
    # each block's ellipse updates its conditional: the sweep keeps the joint, correlations included
    log_density, reference, mean, covariance = _correlated_gaussian_case()
    draws, statistics = elliptical_chain(
        log_density,
        reference,
        torch.zeros(4, dtype=torch.float64),
        warmup_steps=200,
        num_samples=6000,
        thinning=1,
        generator=torch.Generator().manual_seed(0),
        blocks=blocks,
    )
    assert statistics.blocks == (2 if blocks == 2 else 3)
    torch.testing.assert_close(draws.mean(0), mean, atol=0.08, rtol=0)
    torch.testing.assert_close(torch.cov(draws.T), covariance, atol=0.06, rtol=0)


def test_blocks_default_to_about_root_d_and_are_recorded_with_their_cost():
    posterior = _flat_posterior(mi.GaussianPrior(0.0, 1.0), features=9)
    samples = _sample(posterior, 40, warmup_steps=5)
    assert samples.extra["blocks"] == 3  # round(√9)
    # a flat likelihood holds the first point on every ellipse: one evaluation per block
    assert all(3.0 <= e <= 3.1 for e in samples.extra["evaluations_per_iteration"])
    assert samples._slice_evaluations() == pytest.approx(1.0, abs=0.04)
    one = _sample(posterior, 40, warmup_steps=5, blocks=1)
    assert one.extra["blocks"] == 1 and not torch.equal(one.samples, samples.samples)
    assert _sample(posterior, 4, warmup_steps=0, blocks=np.int64(9)).extra["blocks"] == 9  # any integral count


@pytest.mark.parametrize(
    ("blocks", "message"),
    [
        (0, r"blocks must be between 1 and d = 3 \(coordinates\); got 0"),
        (4, r"between 1 and d = 3 .*got 4"),
        ("all", "blocks must be None, an int or a partition of the 3 coordinates; got str"),
        (True, "blocks must be None, an int or a partition of the 3 coordinates; got bool"),
        ([[0, 1], [1, 2]], r"coordinate 1 is in blocks\[0\] and in blocks\[1\]"),
        ([[0, 0], [1, 2]], r"coordinate 0 appears twice in blocks\[0\]"),
        ([[0], [2]], r"blocks leave out coordinate\(s\) \[1\]: each of the 3 must be in exactly one block"),
        ([[0, 1, 2], []], r"blocks\[1\] is empty"),
        ([[0, 1], [3]], r"blocks\[1\] holds coordinate 3, outside 0..2"),
        ([[0.0, 1.0], [2.0]], r"blocks\[0\] must hold integer coordinates"),
    ],
)
def test_bad_blocks_are_named(blocks, message):
    posterior = _flat_posterior(mi.GaussianPrior(0.0, 1.0), features=3)
    with pytest.raises(mi.errors.ArgumentError, match=message):
        _sample(posterior, 5, blocks=blocks)


def test_blocks_are_a_setting_of_the_kernel_that_has_them():
    with pytest.raises(TypeError, match="blocks"):
        mi.inference.NUTS(blocks=2)
