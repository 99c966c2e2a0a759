"""PolicyWalk as a kernel of sample_posterior: the baseline's chain, the lattice's target, its refusals."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import baselines


def _posterior(prior, beta=2.0):
    generator = torch.Generator().manual_seed(3)
    mdp = random_mdp(8, 3, discount=0.9, generator=generator, num_features=3)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(3, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=4, horizon=6, generator=generator)
    return mi.LogPosterior(mi.LinearReward(mdp.features), prior, mi.BoltzmannLikelihood(mdp, demos, beta=beta))


def _walk(posterior, draws, warmup, **options):
    settings = {"num_chains": 2, "generator": 0, "progress": False, "warn": False} | options
    kernel = settings.pop("kernel", mi.inference.PolicyWalk())
    return mi.sample_posterior(posterior, draws, warmup_steps=warmup, kernel=kernel, **settings)


def test_a_chain_is_the_baselines_chain_from_the_same_seed():
    # one loop for both: the kernel's chain and baselines.PolicyWalk's agree draw for draw
    posterior = _posterior(mi.UniformPrior(-1.0, 1.0))
    samples = _walk(posterior, 300, 50)
    walk = baselines.PolicyWalk(posterior, num_samples=350, burn_in=50, generator=samples.extra["chain_seeds"][0])
    result = walk.run(warn=False)
    assert torch.equal(samples.samples[0], result.samples[0])
    assert float(samples.acceptance[0]) == result.acceptance_rate and samples.kernel == "policy_walk"
    assert not torch.equal(samples.samples[0], samples.samples[1])  # each chain has its own seed


def test_a_flat_likelihood_gives_the_uniform_lattice_and_workers_give_the_same_draws():
    # β ≈ 0: the posterior is the uniform prior on [-1, 1]³, mean 0 and variance 1/3 on a fine lattice
    posterior = _posterior(mi.UniformPrior(-1.0, 1.0), beta=1e-12)
    samples = _walk(posterior, 600, 50, kernel=mi.inference.PolicyWalk(step_size=0.25, thinning=2))
    assert samples.samples.shape == (2, 600, 3) and samples.extra["thinning"] == 2
    error = 4 * (1 / 3) ** 0.5 / samples.ess("mean").sqrt()
    assert bool((samples.mean.abs() <= error).all()), (samples.mean, error)
    on_lattice = (samples.samples + 1.0) / 0.25
    assert torch.allclose(on_lattice, on_lattice.round(), atol=1e-9)
    here = _walk(posterior, 50, 10)
    assert torch.equal(here.samples, _walk(posterior, 50, 10, processes=2).samples)


def test_refusals_name_the_rule():
    with pytest.raises(mi.errors.ArgumentError, match="PolicyWalk needs a prior with a box"):
        _walk(_posterior(mi.GaussianPrior(0.0, 1.0)), 5, 0)
    with pytest.raises(mi.errors.ArgumentError, match="step_size must be a finite number > 0; got -0.1"):
        mi.inference.PolicyWalk(step_size=-0.1)
    with pytest.raises(mi.errors.ArgumentError, match="thinning must be an int >= 1; got 0"):
        mi.inference.PolicyWalk(thinning=0)
    with pytest.raises(mi.errors.ArgumentError, match=r"PolicyWalk\(\); got the string 'policy_walk'"):
        _walk(_posterior(mi.UniformPrior(-1.0, 1.0)), 5, 0, kernel="policy_walk")
