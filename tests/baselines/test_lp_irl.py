"""LP-IRL (Ng & Russell 2000 §5): its LP is solved exactly and its policy is expert-consistent."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from mapirl_paper import make_problem
from torch_mapirl.baselines import lp_irl
from torch_mapirl.baselines._lp_irl import _solve_lp


@pytest.fixture(scope="module")
def problem():
    return make_problem("gridworld", size=8, block=4, seed=0)


def test_lp_optimum_beats_random_feasible_points():
    # the LP maximizes a concave piecewise-linear function over the box: no feasible point may do better
    rng = np.random.default_rng(0)
    gaps = rng.normal(size=(5, 3))
    weight, objective = _solve_lp(gaps, 1.0)

    def value(w):
        return float(np.minimum(gaps @ w, 2 * gaps @ w).sum())

    assert abs(value(weight) - objective) < 1e-7 and bool((np.abs(weight) <= 1 + 1e-9).all())
    assert all(value(rng.uniform(-1, 1, 3)) <= objective + 1e-9 for _ in range(2000))


def test_lp_irl_recovers_an_expert_consistent_policy(problem):
    result = lp_irl(problem.mdp, problem.demonstrations, iterations=15, generator=0)
    assert result.policies.shape == (15, 64) and len(result.history) == 15
    assert bool((result.weight.abs() <= 1 + 1e-9).all())
    learned = problem.mdp.linear_reward(result.weight)
    assert mi.metrics.value_loss(problem.mdp, problem.true_reward, learned) < 0.5
    # the final LP's objective is the margin of the expert over every policy it has seen
    assert result.objective == result.history[-1] > 0


def test_infinite_horizon_is_pushed_to_the_lower_corner(problem):
    # LP-IRL read literally (horizon="infinite"): μ^π over 1/(1−γ) = 100 steps against the data's 39.5 makes every
    # cᵢ negative along 1, so the LP drives w to −1 — why "match_data" is the default
    result = lp_irl(problem.mdp, problem.demonstrations, iterations=5, horizon="infinite")
    assert bool((result.weight == -1).all())


def test_lp_irl_is_seeded(problem):
    first = lp_irl(problem.mdp, problem.demonstrations, iterations=3, generator=5)
    second = lp_irl(problem.mdp, problem.demonstrations, iterations=3, generator=torch.Generator().manual_seed(5))
    assert torch.equal(first.weight, second.weight) and torch.equal(first.policies, second.policies)


def test_lp_irl_argument_errors(problem):
    with pytest.raises(mi.errors.ArgumentError, match="iterations must be an int >= 1; got 0"):
        lp_irl(problem.mdp, problem.demonstrations, iterations=0)
    with pytest.raises(mi.errors.ArgumentError, match="bound must be a finite number > 0; got -1"):
        lp_irl(problem.mdp, problem.demonstrations, bound=-1)
    with pytest.raises(mi.errors.ArgumentError, match="generator must be a torch.Generator or an int seed"):
        lp_irl(problem.mdp, problem.demonstrations, generator="x")
    with pytest.raises(mi.errors.ArgumentError, match="horizon must be 'match_data', 'infinite' or a positive int"):
        lp_irl(problem.mdp, problem.demonstrations, horizon=0)
    with pytest.raises(mi.errors.ArgumentError, match="lp_irl needs an MDP with features"):
        lp_irl(mi.TabularMDP(problem.mdp.transitions, 0.9, problem.mdp.initial), problem.demonstrations)
