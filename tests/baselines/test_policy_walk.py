"""PolicyWalk: the chain's posterior mean against lattice quadrature, seeding, and bad input."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper import build_posterior, make_problem
from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl.baselines import PolicyWalk


def _chain_posterior(prior="gaussian", beta=1.1):
    return build_posterior(make_problem("chain"), "boltzmann", prior, beta=beta)


def _lattice_mean(walk: PolicyWalk) -> torch.Tensor:
    """The exact posterior mean over the walk's lattice (its stationary distribution)."""
    levels = [torch.arange(int(k) + 1) for k in walk.levels]
    grid = torch.cartesian_prod(*levels)
    weights = walk.weight_of(grid)
    log_p = torch.tensor([walk.log_posterior(w) for w in weights])
    p = torch.softmax(log_p, 0)
    return (p[:, None] * weights).sum(0)


@pytest.mark.slow
@pytest.mark.parametrize("prior", ["gaussian", "uniform"])
def test_chain_posterior_mean_matches_lattice_quadrature(prior):
    walk = PolicyWalk(_chain_posterior(prior), step_size=0.1, num_samples=10000, burn_in=0.1, generator=7)
    result = walk.run()
    exact = _lattice_mean(walk)
    # Monte-Carlo standard error by batch means over the kept samples
    kept = result.trace[result.burn_in :]
    assert torch.equal(result.samples[0], kept) and torch.equal(result.mean, kept.mean(0))
    batches = kept[: kept.shape[0] // 20 * 20].reshape(20, -1, 2).mean(1)
    standard_error = batches.std(0) / math.sqrt(20)
    assert bool((standard_error < 0.05).all())  # the comparison is not vacuous
    assert bool(((result.mean - exact).abs() <= 4 * standard_error + 1e-3).all()), (result.mean, exact)
    assert 0.2 < result.acceptance_rate < 1.0
    assert result.trace.shape == (10000, 2) and result.samples.shape == (1, 9000, 2) and result.burn_in == 1000


def test_the_region_cache_skips_most_solves():
    result = PolicyWalk(_chain_posterior(), num_samples=2000, generator=1).run(warn=False)
    assert result.solver.hits > 10 * result.solver.solves


def test_seeded_runs_repeat_exactly():
    a = PolicyWalk(_chain_posterior(), num_samples=300, generator=3).run(warn=False)
    b = PolicyWalk(_chain_posterior(), num_samples=300, generator=3).run(warn=False)
    c = PolicyWalk(_chain_posterior(), num_samples=300, generator=4).run(warn=False)
    assert torch.equal(a.samples, b.samples) and not torch.equal(a.samples, c.samples)


def test_gridworld_birl_mean_is_expert_consistent():
    problem = make_problem("gridworld", size=8, block=4, seed=2)
    posterior = build_posterior(problem, "boltzmann", "gaussian", beta=20.0)
    result = PolicyWalk(posterior, num_samples=1500, generator=0).run(warn=False)  # a short walk
    learned = posterior.reward_model.reward_at(result.mean)
    assert mi.metrics.value_loss(problem.mdp, problem.true_reward, learned) < 0.5
    assert bool(((result.samples >= -1) & (result.samples <= 1)).all())


def test_bad_arguments():
    posterior = _chain_posterior()
    with pytest.raises(mi.errors.ArgumentError, match="needs a prior with a box"):
        PolicyWalk(mi.LogPosterior(posterior.reward_model, None, posterior.likelihood))
    with pytest.raises(mi.errors.ArgumentError, match="step_size must be a finite number > 0"):
        PolicyWalk(posterior, step_size=-0.1)
    with pytest.raises(mi.errors.ArgumentError, match="burn_in as a fraction must lie in"):
        PolicyWalk(posterior, burn_in=1.5)
    with pytest.raises(mi.errors.ArgumentError, match="num_samples must be an int >= 1"):
        PolicyWalk(posterior, num_samples=0)
    with pytest.raises(mi.errors.ArgumentError, match="initial must have 2 entries"):
        PolicyWalk(posterior, initial=torch.zeros(3)).run()
    assert PolicyWalk(posterior).log_posterior(torch.tensor([2.0, 0.5])) == -math.inf


def test_the_closed_form_likelihood_walks_the_chain_of_autograds():
    closed = PolicyWalk(_chain_posterior(), num_samples=400, generator=5)
    assert closed._evaluation.closed_form  # the library's own pieces
    generic = PolicyWalk(_chain_posterior(), num_samples=400, generator=5)
    generic._evaluation = PosteriorEvaluation(generic.posterior, closed_forms=False)  # the modules' forward
    a, b = closed.run(warn=False), generic.run(warn=False)
    assert torch.equal(a.trace, b.trace)
    torch.testing.assert_close(a.log_posterior, b.log_posterior, rtol=1e-12, atol=1e-12)
