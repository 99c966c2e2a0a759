"""fit_map(restarts=k): k fits from the given θ and the prior's draws, the best returned, all recorded."""

from __future__ import annotations

import functools

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import gridworld_problem
from torch_mapirl._posterior import flat_parameters


def _posterior(seed=0):
    mdp, weight, _, _, demos = gridworld_problem(6, 3, seed=seed, trajectories=5, horizon=20)
    likelihood = mi.PolicyMatchingLikelihood(mdp, demos, beta=1.0, policy_beta=10.0)
    return mi.LogPosterior(mi.LinearReward(mdp), mi.GaussianPrior(0.0, 0.5, -1.0, 1.0), likelihood)


def test_restarts_return_the_best_fit_and_record_every_one():
    posterior = _posterior()
    single = mi.fit_map(_posterior())
    result = mi.fit_map(posterior, restarts=4, generator=torch.Generator().manual_seed(0))
    assert len(result.restarts) == 4
    assert result.log_posterior == max(r.log_posterior for r in result.restarts)
    assert result.restarts[0].log_posterior == single.log_posterior  # the first fit starts from the given θ
    assert result.log_posterior >= single.log_posterior
    assert torch.equal(flat_parameters(posterior.reward_model).detach(), result.weight)
    starts = {tuple(r.history[:1]) for r in result.restarts}
    assert len(starts) == 4  # four different starting points
    again = mi.fit_map(_posterior(), restarts=4, generator=torch.Generator().manual_seed(0))
    assert torch.equal(again.weight, result.weight)  # same generator state, same answer


def test_restart_callbacks_see_every_fit_and_end_once(tmp_path):
    steps, ends = [], []

    class Recorder:
        def __call__(self, info):
            steps.append(info.step)

        def on_end(self, result):
            ends.append(result)

    result = mi.fit_map(
        _posterior(), max_steps=3, restarts=2, generator=torch.Generator().manual_seed(1), callback=Recorder()
    )
    assert steps.count(0) == 2 and len(ends) == 1 and ends[0] is not None and len(ends[0].restarts) == 2
    assert result.steps <= 3


def test_restart_argument_errors(tmp_path):
    posterior = _posterior()
    with pytest.raises(mi.errors.ArgumentError, match="restarts must be an int >= 1; got 0"):
        mi.fit_map(posterior, restarts=0)
    with pytest.raises(mi.errors.ArgumentError, match="pass generator=torch.Generator"):
        mi.fit_map(posterior, restarts=2)
    with pytest.raises(mi.errors.ArgumentError, match="cannot share one checkpoint file"):
        mi.fit_map(posterior, restarts=2, generator=torch.Generator(), checkpoint=tmp_path / "fit.pt")
    with pytest.raises(mi.errors.ArgumentError, match="need a fresh optimizer per fit"):
        mi.fit_map(posterior, torch.optim.SGD(posterior.parameters(), lr=0.1), restarts=2, generator=torch.Generator())
    flat = mi.LogPosterior(posterior.reward_model, None, posterior.likelihood)
    with pytest.raises(
        mi.errors.ArgumentError, match="draw starting points from the prior, but posterior.prior is None"
    ):
        mi.fit_map(flat, restarts=2, generator=torch.Generator())
    adam = mi.fit_map(
        posterior, functools.partial(torch.optim.Adam, lr=0.05), max_steps=5, restarts=2, generator=torch.Generator()
    )
    assert len(adam.restarts) == 2
