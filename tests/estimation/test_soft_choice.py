"""The soft-choice (dynamic discrete choice) likelihood: fixed point, adjoint gradient, second order."""

from __future__ import annotations

import warnings

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp


def _problem(discount=0.95, sparse=False, seed=0):
    generator = torch.Generator().manual_seed(seed)
    mdp = random_mdp(7, 3, discount=discount, generator=generator, sparse=sparse)
    demos = mi.Demonstrations(
        torch.randint(0, 7, (5, 6), generator=generator), torch.randint(0, 3, (5, 6), generator=generator)
    )
    reward = torch.randn(7, 3, generator=generator, dtype=torch.float64)
    return mdp, demos, reward


def test_fixed_point_matches_a_long_value_iteration():
    mdp, demos, reward = _problem(discount=0.99)
    likelihood = mi.SoftChoiceLikelihood(mdp, demos, temperature=0.7)
    reference = mi.mdp.soft_value_iteration(mdp, reward, temperature=0.7, method="iteration", max_iterations=200_000)
    assert reference.converged
    torch.testing.assert_close(likelihood.log_choice_probabilities(reward), reference.log_policy, rtol=0, atol=1e-11)
    assert likelihood.last_iterations <= 10  # Newton: a handful of solves, not thousands of sweeps


def test_newton_converges_in_a_handful_of_steps_at_rusts_discount():
    mdp, demos, reward = _problem(discount=0.9999)
    likelihood = mi.SoftChoiceLikelihood(mdp, demos)
    log_policy = likelihood.log_choice_probabilities(reward)
    assert likelihood.last_iterations <= 12
    q, values = likelihood.fixed_point(reward)
    backed_up = torch.logsumexp(reward + 0.9999 * mdp.expected_next(values), dim=-1)
    assert float((backed_up - values).abs().max()) <= 1e-12 * float(values.abs().max()) * 10
    torch.testing.assert_close(log_policy.exp().sum(-1), torch.ones(7, dtype=torch.float64))


def test_warm_start_gives_the_cold_solution():
    mdp, demos, reward = _problem()
    warm = mi.SoftChoiceLikelihood(mdp, demos)
    warm(reward + 3.0 * torch.randn(7, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(5)))
    cold = mi.SoftChoiceLikelihood(mdp, demos)
    torch.testing.assert_close(warm(reward), cold(reward), rtol=1e-13, atol=0)


def test_zero_discount_is_the_static_logit():
    mdp, demos, reward = _problem(discount=0.0)
    likelihood = mi.SoftChoiceLikelihood(mdp, demos, temperature=2.0)
    torch.testing.assert_close(likelihood.log_choice_probabilities(reward), torch.log_softmax(reward / 2.0, dim=-1))


def test_the_value_is_the_counts_times_the_log_policy():
    mdp, demos, reward = _problem()
    likelihood = mi.SoftChoiceLikelihood(mdp, demos)
    log_policy = likelihood.log_choice_probabilities(reward)
    by_hand = sum(float(log_policy[s, a]) for s, a in zip(demos.states.flatten(), demos.actions.flatten(), strict=True))
    assert float(likelihood(reward)) == pytest.approx(by_hand, rel=1e-13)
    mean = mi.SoftChoiceLikelihood(mdp, demos, aggregate="mean")
    assert float(mean(reward)) == pytest.approx(by_hand / demos.total_steps, rel=1e-13)


@pytest.mark.parametrize("state_only", [False, True])
def test_gradient_and_second_derivatives_pass_gradcheck(state_only):
    mdp, demos, reward = _problem()
    likelihood = mi.SoftChoiceLikelihood(mdp, demos, temperature=0.8)
    point = (reward[:, 0] if state_only else reward).clone().requires_grad_(True)
    assert torch.autograd.gradcheck(likelihood, (point,))
    assert torch.autograd.gradgradcheck(likelihood, (point,))


def test_gradient_against_central_differences_at_rusts_discount():
    mdp, demos, reward = _problem(discount=0.9999)
    likelihood = mi.SoftChoiceLikelihood(mdp, demos)
    point = reward.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(likelihood(point), point)
    step = 1e-6
    for s, a in [(0, 0), (3, 1), (6, 2)]:
        bump = torch.zeros_like(reward)
        bump[s, a] = step
        difference = (float(likelihood(reward + bump)) - float(likelihood(reward - bump))) / (2 * step)
        assert float(grad[s, a]) == pytest.approx(difference, rel=1e-5, abs=1e-7)


def test_batched_rewards_match_one_at_a_time():
    mdp, demos, reward = _problem()
    likelihood = mi.SoftChoiceLikelihood(mdp, demos)
    batch = torch.stack([reward, 2 * reward, -reward]).requires_grad_(True)
    values = likelihood(batch)
    (grads,) = torch.autograd.grad(values.sum(), batch)
    for k in range(3):
        single = batch[k].detach().clone().requires_grad_(True)
        value = likelihood(single)
        (grad,) = torch.autograd.grad(value, single)
        torch.testing.assert_close(values[k], value, rtol=1e-13, atol=0)
        torch.testing.assert_close(grads[k], grad, rtol=1e-11, atol=1e-13)


def test_sparse_mdp_gives_the_dense_value_and_gradient():
    dense, demos, reward = _problem()
    sparse, _, _ = _problem(sparse=True)
    results = []
    for mdp in (dense, sparse):
        point = reward.clone().requires_grad_(True)
        value = mi.SoftChoiceLikelihood(mdp, demos)(point)
        results.append((value, torch.autograd.grad(value, point)[0]))
    torch.testing.assert_close(results[0][0], results[1][0], rtol=1e-13, atol=0)
    torch.testing.assert_close(results[0][1], results[1][1], rtol=1e-11, atol=1e-13)


def test_maximum_likelihood_recovers_the_reward_of_simulated_choices():
    generator = torch.Generator().manual_seed(3)
    mdp = random_mdp(6, 2, discount=0.9, generator=generator, num_features=None)
    features = torch.randn(6, 2, 2, generator=generator, dtype=torch.float64)
    mdp = mi.TabularMDP(mdp.transitions, 0.9, features=features)
    truth = torch.tensor([1.0, -0.5], dtype=torch.float64)
    policy = (
        mi.SoftChoiceLikelihood(mdp, mi.Demonstrations.from_pairs([0], [0]))
        .log_choice_probabilities(mdp.linear_reward(truth))
        .exp()
    )
    demos = mi.Demonstrations.sample(mdp, policy, 400, 20, generator)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, mi.SoftChoiceLikelihood(mdp, demos))
    estimates = mi.estimate(posterior, mi.fit_map(posterior))
    assert ((estimates.theta - truth).abs() <= 4 * estimates.standard_errors).all()


def test_bad_arguments_name_the_rule():
    mdp, demos, _ = _problem()
    with pytest.raises(mi.errors.ArgumentError, match="temperature must be a finite number > 0; got -1.0"):
        mi.SoftChoiceLikelihood(mdp, demos, temperature=-1)
    with pytest.raises(mi.errors.ArgumentError, match="max_iterations"):
        mi.SoftChoiceLikelihood(mdp, demos, max_iterations=0)
    with pytest.raises(mi.errors.ArgumentError, match="aggregate"):
        mi.SoftChoiceLikelihood(mdp, demos, aggregate="median")
    undiscounted = mi.TabularMDP(mdp.transitions, 1.0)
    with pytest.raises(mi.errors.MapIRLError, match="SoftChoiceLikelihood"):
        mi.SoftChoiceLikelihood(undiscounted, demos)


def test_a_capped_solve_warns():
    mdp, demos, reward = _problem(discount=0.99)
    likelihood = mi.SoftChoiceLikelihood(mdp, demos, max_iterations=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        likelihood(reward)
    assert any(
        issubclass(w.category, mi.errors.ConvergenceWarning) and "max_iterations=1" in str(w.message) for w in caught
    )
