"""Occupancy measures: their defining equations, normalization, and Monte Carlo agreement."""

from __future__ import annotations

import torch

import torch_mapirl as mi
from tests.helpers import random_mdp


def test_occupancy_sums_and_structure(generator):
    for sparse in (False, True):
        mdp = random_mdp(7, 3, discount=0.95, generator=generator, sparse=sparse, density=0.5)
        policy = torch.randint(0, 3, (7,), generator=generator)
        d = mi.mdp.state_occupancy(mdp, policy)
        rho = mi.mdp.state_action_occupancy(mdp, policy)
        torch.testing.assert_close(d.sum(), torch.tensor(1 / (1 - 0.95)))
        assert bool((d >= 0).all())
        expected = torch.zeros(7, 3)
        expected[torch.arange(7), policy] = d
        torch.testing.assert_close(rho, expected)


def test_occupancy_solves_its_fixed_point_and_gives_the_value(generator):
    mdp = random_mdp(6, 3, discount=0.9, generator=generator, density=0.6)
    policy = torch.softmax(torch.randn(6, 3, generator=generator), -1)
    rho = mi.mdp.state_action_occupancy(mdp, policy)
    # D = α + γ Tᵀ(π ⊙ D), iterated to convergence
    d = mdp.initial.clone()
    for _ in range(600):
        d = mdp.initial + 0.9 * mdp.expected_previous(policy * d[:, None])
    torch.testing.assert_close(rho, policy * d[:, None])
    reward = torch.randn(6, 3, generator=generator)
    value = mdp.initial @ mi.mdp.policy_evaluation(mdp, reward, policy)
    torch.testing.assert_close((rho * reward).sum(), value)


def test_finite_horizon_occupancy(generator):
    mdp = random_mdp(5, 2, discount=0.9, generator=generator)
    policy = torch.randint(0, 2, (5,), generator=generator)
    rho = mi.mdp.state_action_occupancy(mdp, policy, horizon=7)
    torch.testing.assert_close(rho.sum(), torch.tensor((1 - 0.9**7) / (1 - 0.9)))
    long = mi.mdp.state_action_occupancy(mdp, policy, horizon=600)
    torch.testing.assert_close(long, mi.mdp.state_action_occupancy(mdp, policy))
    time_varying = torch.stack([policy] * 7)
    torch.testing.assert_close(mi.mdp.state_action_occupancy(mdp, time_varying, horizon=7), rho)
    torch.testing.assert_close(mi.mdp.state_occupancy(mdp, policy, horizon=7), rho.sum(1))


def test_occupancy_matches_monte_carlo(generator):
    mdp = random_mdp(5, 2, discount=0.8, generator=generator)
    policy = torch.tensor([0, 1, 1, 0, 1])
    demos = mi.Demonstrations.sample(mdp, policy, 4000, 40, generator)
    empirical = demos.occupancy(mdp)
    exact = mi.mdp.state_action_occupancy(mdp, policy, horizon=40)
    # each entry is a mean of 4000 bounded discounted counts: standard error < 0.05
    torch.testing.assert_close(empirical, exact, atol=0.15, rtol=0)


def test_reusing_a_factorization(generator):
    mdp = random_mdp(6, 3, discount=0.9, generator=generator)
    policy = torch.randint(0, 3, (6,), generator=generator)
    factorization = mi.mdp.factorize_policy(mdp, policy)
    torch.testing.assert_close(
        mi.mdp.state_occupancy(mdp, policy, factorization=factorization), mi.mdp.state_occupancy(mdp, policy)
    )
