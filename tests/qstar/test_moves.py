"""Moving a posterior, a likelihood or an OptimalQ moves its MDP, its data and its cache with it."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp

LIKELIHOODS = [
    mi.BoltzmannLikelihood,
    mi.MaxEntLikelihood,
    mi.PolicyMatchingLikelihood,
    mi.ValueLikelihood,
    mi.GameLikelihood,
]


def _posterior(likelihood_class, generator):
    mdp = random_mdp(6, 3, discount=0.9, generator=generator, num_features=4)
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(4, generator=generator))).policy
    demos = mi.Demonstrations.sample(mdp, policy, num_trajectories=4, horizon=10, generator=generator)
    model = mi.LinearReward(mdp.features)
    with torch.no_grad():
        model.weight.copy_(torch.randn(4, generator=generator) * 0.3)
    prior = mi.GaussianPrior(loc=0.0, scale=1.0)
    return mi.LogPosterior(model, prior, likelihood_class(mdp, demos, beta=2.0))


@pytest.mark.parametrize("likelihood_class", LIKELIHOODS, ids=lambda c: c.__name__)
def test_to_float32_moves_the_mdp_and_the_objective(likelihood_class, generator):
    posterior = _posterior(likelihood_class, generator)
    reference = posterior()
    likelihood = posterior.likelihood
    posterior.to(torch.float32)
    assert likelihood.mdp.dtype == torch.float32
    if likelihood.optimal_q is not None:
        assert likelihood.optimal_q.mdp is likelihood.mdp  # still one shared MDP
    value = posterior()
    assert value.dtype == torch.float32
    torch.testing.assert_close(value.double(), reference.detach(), rtol=1e-4, atol=1e-4)
    value.backward()  # the adjoint runs in the moved dtype too
    assert posterior.reward_model.weight.grad.dtype == torch.float32
    posterior.to(torch.float64)
    assert likelihood.mdp.dtype == torch.float64
    torch.testing.assert_close(posterior(), reference)


def test_optimal_q_move_drops_regions_of_the_old_dtype(generator):
    mdp = random_mdp(6, 3, discount=0.9, generator=generator)
    solver = mi.OptimalQ(mdp)
    reward = torch.randn(6, generator=generator)
    expected = solver(reward)
    assert solver.cache_info().regions == 1
    solver.to(torch.float32)
    assert solver.mdp.dtype == torch.float32 and solver.cache_info().regions == 0
    q = solver(reward.float())
    assert q.dtype == torch.float32
    torch.testing.assert_close(q.double(), expected, rtol=1e-5, atol=1e-5)


def test_a_refused_dtype_leaves_everything_in_place(generator):
    posterior = _posterior(mi.BoltzmannLikelihood, generator)
    with pytest.raises(mi.errors.MDPTypeError, match="dtype must be torch.float32 or torch.float64"):
        posterior.half()
    assert posterior.likelihood.mdp.dtype == torch.float64
    assert posterior.likelihood.counts.dtype == torch.float64
    assert posterior.reward_model.weight.dtype == torch.float64


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_to_cuda_moves_the_mdp_and_the_demonstrations(generator):
    posterior = _posterior(mi.BoltzmannLikelihood, generator)
    reference = posterior().detach()
    posterior.to("cuda")
    likelihood = posterior.likelihood
    assert likelihood.mdp.device.type == "cuda" and likelihood.demonstrations.states.device.type == "cuda"
    torch.testing.assert_close(posterior().cpu(), reference)
