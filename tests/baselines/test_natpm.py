"""NatPM: its gradient is f_J's, its natural step differs from PlainPM's and ascends f_J."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper import make_problem
from torch_mapirl.baselines import natpm, policy_matching_step


@pytest.fixture(scope="module")
def problem():
    return make_problem("gridworld", size=8, block=2, seed=1)


def test_objective_and_gradient_match_the_policy_matching_likelihood(problem):
    weight = problem.true_weight + 0.05
    objective, gradient, _, _ = policy_matching_step(problem.mdp, problem.demonstrations, weight, policy_beta=2.0)
    # NatPM is the paper's f_J, normalized per demonstrated step: the likelihood's "mean"
    likelihood = mi.PolicyMatchingLikelihood(problem.mdp, problem.demonstrations, policy_beta=2.0, aggregate="mean")
    model = mi.LinearReward(problem.mdp, weight)
    value = likelihood(model())
    value.backward()
    assert objective == pytest.approx(float(value.detach()), rel=1e-12)
    torch.testing.assert_close(gradient, model.weight.grad)


def test_natural_step_differs_from_the_plain_one_and_ascends(problem):
    weight = problem.true_weight * 0.5
    objective, gradient, direction, _ = policy_matching_step(problem.mdp, problem.demonstrations, weight)
    cosine = float(gradient @ direction) / float(gradient.norm() * direction.norm())
    assert 0 < cosine < 0.999  # an ascent direction, but not the gradient's
    small = policy_matching_step(problem.mdp, problem.demonstrations, weight + 1e-4 * direction / direction.norm())
    assert small[0] > objective


@pytest.mark.parametrize("natural", [True, False], ids=["natpm", "plainpm"])
def test_runs_ascend_f_j_and_respect_the_box(problem, natural):
    result = natpm(problem.mdp, problem.demonstrations, steps=15, natural=natural)
    assert result.history[-1] > result.history[0]
    assert all(b >= a - 1e-12 for a, b in zip(result.history, result.history[1:], strict=False))
    assert bool((result.weight.abs() <= 1).all())


def test_argument_errors(problem):
    with pytest.raises(mi.errors.ArgumentError, match="steps must be an int >= 1"):
        natpm(problem.mdp, problem.demonstrations, steps=0)
    with pytest.raises(mi.errors.ArgumentError, match="policy_beta must be a finite number > 0"):
        natpm(problem.mdp, problem.demonstrations, policy_beta=0.0)
    with pytest.raises(mi.errors.ArgumentError, match="state features"):
        natpm(mi.TabularMDP(problem.mdp.transitions, 0.9), problem.demonstrations)
