"""Second order through Q*: gradgradcheck, Hessians against central differences, torch.func."""

from __future__ import annotations

import pytest
import torch
import torch.func as tf

import torch_mapirl as mi
from tests.helpers import random_mdp


@pytest.fixture
def mdp(generator):
    return random_mdp(6, 3, discount=0.9, generator=generator, num_features=4)


def _demos(mdp, generator):
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.randn(4, generator=generator))).policy
    return mi.Demonstrations.sample(mdp, policy, num_trajectories=5, horizon=8, generator=generator)


@pytest.mark.parametrize("shape", [(6,), (6, 3), (2, 6), (2, 6, 3)], ids=str)
def test_gradgradcheck_of_optimal_q(mdp, generator, shape):
    solver = mi.OptimalQ(mdp)
    reward = torch.randn(*shape, generator=generator, requires_grad=True)
    assert torch.autograd.gradgradcheck(lambda r: solver(r, return_values=True), (reward,))


def _central_hessian(function, x, eps=1e-6):
    """Central differences of the autograd gradient, one coordinate at a time."""

    def gradient(point):
        point = point.detach().requires_grad_()
        return torch.autograd.grad(function(point), point)[0].reshape(-1)

    flat = x.reshape(-1)
    rows = []
    for i in range(flat.numel()):
        step = torch.zeros_like(flat)
        step[i] = eps
        rows.append((gradient((flat + step).view_as(x)) - gradient((flat - step).view_as(x))) / (2 * eps))
    return torch.stack(rows)


LIKELIHOODS = {
    "boltzmann": lambda mdp, demos: mi.BoltzmannLikelihood(mdp, demos, beta=3.0),
    "maxent": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=3.0),
    "policy_matching": lambda mdp, demos: mi.PolicyMatchingLikelihood(mdp, demos, beta=3.0),
    "value_q2": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=3.0, power=2),
}


@pytest.mark.parametrize("name", LIKELIHOODS)
def test_hessian_of_every_likelihood_matches_central_differences(mdp, generator, name):
    likelihood = LIKELIHOODS[name](mdp, _demos(mdp, generator))
    weight = torch.randn(4, generator=generator) * 0.5
    features = mdp.features

    def log_likelihood(w):
        return likelihood(features @ w)

    # away from region boundaries: the optimal policy is the same at ±eps in every coordinate
    policy = mi.mdp.policy_iteration(mdp, features @ weight).policy
    for step in 1e-5 * torch.eye(4):
        for sign in (1, -1):
            assert torch.equal(mi.mdp.policy_iteration(mdp, features @ (weight + sign * step)).policy, policy)
    hessian = torch.autograd.functional.hessian(log_likelihood, weight)
    torch.testing.assert_close(hessian, _central_hessian(log_likelihood, weight), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(hessian, hessian.T, rtol=1e-10, atol=1e-10)


# torch's forward-mode AD loads its jvp decompositions through torch.jit.script, which warns
@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_torch_func_hessian_and_hvps_agree_with_autograd(mdp, generator):
    likelihood = mi.BoltzmannLikelihood(mdp, _demos(mdp, generator), beta=3.0)
    prior = mi.GaussianPrior(loc=0.0, scale=1.0)
    reward = torch.randn(6, 3, generator=generator)
    direction = torch.randn(6, 3, generator=generator)

    def log_posterior(r):
        return likelihood(r) + prior(r.reshape(-1))

    hessian = torch.autograd.functional.hessian(log_posterior, reward).reshape(18, 18)
    expected = (hessian @ direction.reshape(-1)).view(6, 3)
    forward_over_reverse = tf.jvp(tf.grad(log_posterior), (reward,), (direction,))[1]
    _, pullback = tf.vjp(tf.grad(log_posterior), reward)
    torch.testing.assert_close(forward_over_reverse, expected)
    torch.testing.assert_close(pullback(direction)[0], expected)
    torch.testing.assert_close(tf.hessian(log_posterior)(reward).reshape(18, 18), hessian)
    _, hvp = torch.autograd.functional.hvp(log_posterior, reward, direction)
    torch.testing.assert_close(hvp, expected)


def test_vmap_of_optimal_q_equals_the_batch(mdp, generator):
    solver = mi.OptimalQ(mdp)
    rewards = torch.randn(5, 6, 3, generator=generator)
    torch.testing.assert_close(tf.vmap(solver)(rewards), solver(rewards))


def test_create_graph_gradient_of_a_posterior_is_differentiable(mdp, generator):
    model = mi.LinearReward(mdp.features)
    posterior = mi.LogPosterior(model, mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(mdp, _demos(mdp, generator)))
    (grad,) = torch.autograd.grad(posterior(), model.weight, create_graph=True)
    (curvature,) = torch.autograd.grad(grad.sum(), model.weight)
    assert curvature.shape == (4,) and bool(torch.isfinite(curvature).all())


def test_maxent_infinite_horizon_refuses_second_derivatives(mdp, generator):
    likelihood = mi.MaxEntLikelihood(mdp, _demos(mdp, generator), horizon="infinite")
    reward = torch.randn(6, generator=generator, requires_grad=True)
    (grad,) = torch.autograd.grad(likelihood(reward), reward)  # first order still works
    assert bool(torch.isfinite(grad).all())
    with pytest.raises(mi.errors.MapIRLError, match="second derivatives of MaxEntLikelihood need a finite horizon"):
        torch.autograd.grad(likelihood(reward), reward, create_graph=True)


def test_maxent_first_order_gradient_is_unchanged_under_create_graph(mdp, generator):
    likelihood = mi.MaxEntLikelihood(mdp, _demos(mdp, generator))
    reward = torch.randn(6, 3, generator=generator, requires_grad=True)
    (plain,) = torch.autograd.grad(likelihood(reward), reward)
    (graphed,) = torch.autograd.grad(likelihood(reward), reward, create_graph=True)
    torch.testing.assert_close(graphed, plain, rtol=1e-12, atol=1e-12)


def _stack_of(function, rewards):
    return torch.stack([function(r) for r in rewards])


# torch's forward-mode AD loads its jvp decompositions through torch.jit.script, which warns
@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
@pytest.mark.parametrize("transform", ["grad", "jacrev", "jacfwd", "hessian"])
@pytest.mark.parametrize("shape", [(4, 6), (4, 6, 3)], ids=str)
def test_vmap_of_a_derivative_of_optimal_q_equals_the_loop(mdp, generator, transform, shape):
    """A vmap over rewards outside jacrev/jacfwd/hessian equals the loop.

    The rewards' batch and the transform's own vmap (a basis, directions) meet in the adjoint and
    tangent maps; each goes to its own place.
    """
    solver = mi.OptimalQ(mdp)
    weights = torch.randn(6, 3, generator=generator)

    def value(reward):
        q, values = solver(reward, return_values=True)
        return (q.amax(-1) * values).sum() + (q * weights).sum()

    derivative = getattr(tf, transform)(value)
    rewards = torch.randn(*shape, generator=generator)
    torch.testing.assert_close(tf.vmap(derivative)(rewards), _stack_of(derivative, rewards), rtol=1e-12, atol=1e-12)


@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_nested_vmaps_of_a_likelihood_hessian_equal_the_loops(mdp, generator):
    likelihood = mi.BoltzmannLikelihood(mdp, _demos(mdp, generator), beta=3.0)
    hessian = tf.hessian(lambda w: likelihood(mdp.features @ w))
    weights = torch.randn(2, 3, 4, generator=generator) * 0.5
    batched = tf.vmap(tf.vmap(hessian))(weights)
    loop = torch.stack([_stack_of(hessian, row) for row in weights])
    assert batched.shape == (2, 3, 4, 4)
    torch.testing.assert_close(batched, loop, rtol=1e-12, atol=1e-12)
    vector = tf.vmap(tf.jacrev(lambda w: likelihood(mdp.features @ w)))(weights[0])
    torch.testing.assert_close(vector, _stack_of(tf.grad(lambda w: likelihood(mdp.features @ w)), weights[0]))
