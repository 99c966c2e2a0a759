"""Laplace and NUTS on every prior × likelihood of Table 2 that has a gradient."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp

pytest.importorskip("pyro")

PRIORS = {
    "uniform": lambda: mi.UniformPrior(-1.0, 1.0),
    "gaussian": lambda: mi.GaussianPrior(loc=0.0, scale=0.5, low=-1.0, high=1.0),
}
LIKELIHOODS = {
    "boltzmann": lambda mdp, demos: mi.BoltzmannLikelihood(mdp, demos, beta=2.0),
    "maxent": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=2.0),
    "policy_matching": lambda mdp, demos: mi.PolicyMatchingLikelihood(mdp, demos, beta=2.0),
    "value": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=2.0, power=2),
}


@pytest.mark.parametrize("prior", PRIORS)
@pytest.mark.parametrize("likelihood", LIKELIHOODS)
def test_laplace_and_nuts_run_on_every_combination(prior, likelihood):
    generator = torch.Generator().manual_seed(3)
    mdp = random_mdp(6, 3, discount=0.9, generator=generator, num_features=3)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(3, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=4, horizon=6, generator=generator)
    posterior = mi.LogPosterior(mi.LinearReward(mdp.features), PRIORS[prior](), LIKELIHOODS[likelihood](mdp, demos))
    try:
        approximation = mi.laplace(posterior)
    except mi.errors.NotPositiveDefiniteError as error:
        # only a flat prior can leave the precision singular (the likelihood's Hessian may be 0)
        assert prior == "uniform", error
    else:
        assert bool((approximation.marginal_std()[approximation.free] > 0).all())
    samples = mi.sample_posterior(
        posterior,
        10,
        warmup_steps=10,
        num_chains=1,
        generator=torch.Generator().manual_seed(0),
        progress=False,
        warn=False,  # 10 draws: the mechanics, not the mixing
    )
    assert samples.samples.shape == (1, 10, 3) and bool((samples.samples.abs() <= 1).all())
    assert samples.potential_calls > 0
