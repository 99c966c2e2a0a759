"""MMP and MWAL on small gridworlds: they improve their own objectives and recover good policies."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper import make_problem
from torch_mapirl.baselines import mmp, mwal


@pytest.fixture(scope="module")
def problem():
    return make_problem("gridworld", size=8, block=4, seed=0)


def test_mmp_without_loss_stays_at_the_zero_margin_solution(problem):
    # with l = 0 the slack at w = 0 is V*(α; 0) − 0 = 0, so w = 0 minimizes λ/2‖w‖² + ξ^q:
    # the collapse behind Table 2's MMP row (‖w*−w^L‖ ≈ ‖w*‖, large V gap)
    result = mmp(problem.mdp, problem.demonstrations)
    assert result.objective == 0.0 and bool((result.weight == 0).all())


@pytest.mark.parametrize("power", [1, 2])
def test_mmp_with_hamming_loss_decreases_its_objective(problem, power):
    result = mmp(problem.mdp, problem.demonstrations, loss="hamming", power=power, steps=150)
    assert result.objective < result.history[0] and len(result.history) == 150
    assert bool((result.weight.abs() <= 1).all())


def test_mmp_subgradient_matches_the_value_likelihood(problem):
    # without loss and with λ = 0 the objective is the slack ξ = −f_V of ValueLikelihood
    weight = problem.true_weight.clone()
    result = mmp(
        problem.mdp,
        problem.demonstrations,
        lam=0.0,
        steps=2,
        step_size=1e-3,
        initial=weight,
        bounds=None,
        horizon="infinite",
    )
    likelihood = mi.ValueLikelihood(problem.mdp, problem.demonstrations)
    gap = float(likelihood.value_gap(problem.mdp.linear_reward(weight)).detach())
    assert abs(result.history[0] + gap) < 1e-9  # the slack ξ is −f_V


def test_mwal_mixture_nearly_matches_the_expert(problem):
    result = mwal(problem.mdp, problem.demonstrations, iterations=100)
    assert result.policies.shape == (100, 64) and result.weights.shape == (100, 8)
    torch.testing.assert_close(result.weights.sum(1), torch.ones(100))
    optimal = float(problem.mdp.initial @ mi.mdp.policy_iteration(problem.mdp, problem.true_reward).values)
    assert optimal - result.value(problem.mdp, problem.true_reward) < 0.5
    assert result.game_value <= 0  # min over (φ, −φ) of a gap and its negative
    assert result.game_value > min(result.history)


def test_baseline_argument_errors(problem):
    with pytest.raises(mi.errors.ArgumentError, match="power must be 1 or 2"):
        mmp(problem.mdp, problem.demonstrations, power=3)
    with pytest.raises(mi.errors.ArgumentError, match="loss must be None or 'hamming'"):
        mmp(problem.mdp, problem.demonstrations, loss="l2")
    with pytest.raises(mi.errors.ArgumentError, match="steps must be an int >= 1"):
        mmp(problem.mdp, problem.demonstrations, steps=0)
    with pytest.raises(mi.errors.ArgumentError, match="iterations must be an int >= 1"):
        mwal(problem.mdp, problem.demonstrations, iterations=0)
    with pytest.raises(mi.errors.ArgumentError, match="horizon must be"):
        mwal(problem.mdp, problem.demonstrations, horizon="forever")
