"""The posterior's one evaluation: each closed form against autograd through its piece's own forward; the dispatch."""

from __future__ import annotations

import functools

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import envs
from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl.inference import log_posterior_function

PRIORS = {  # of the dimension d of θ
    "none": lambda d: None,
    "gaussian": lambda d: mi.GaussianPrior(0.1, 0.5),
    "gaussian_box": lambda d: mi.GaussianPrior(torch.linspace(-0.2, 0.2, d), 0.5, -2.0, 2.0),
    "laplace_box": lambda d: mi.LaplacePrior(0.0, torch.linspace(0.2, 0.4, d), -2.0, 2.0),
    "uniform": lambda d: mi.UniformPrior(-2.0, 2.0),
}
LIKELIHOODS = {
    "boltzmann": lambda mdp, demos: mi.BoltzmannLikelihood(mdp, demos, beta=2.5),
    "boltzmann_mean": lambda mdp, demos: mi.BoltzmannLikelihood(mdp, demos, beta=2.5, aggregate="mean"),
    "policy_matching": lambda mdp, demos: mi.PolicyMatchingLikelihood(mdp, demos, beta=3.0, policy_beta=2.0),
    "value_q1": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=2.0, power=1),
    "value_q2": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=2.0, power=2, aggregate="mean"),
    "game": lambda mdp, demos: mi.GameLikelihood(mdp, demos, beta=2.0),
    "maxent": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=2.0),
    "maxent_infinite": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=2.0, horizon="infinite"),
}


def _demos(mdp, generator):
    policy = mi.policy_iteration(mdp, torch.randn(mdp.num_states, generator=generator)).policy
    return mi.Demonstrations.sample(mdp, policy, num_trajectories=6, horizon=10, generator=generator)


def _models(mdp, generator):
    features = torch.rand(mdp.num_states, 6, generator=generator)
    state_action = torch.rand(mdp.num_states, mdp.num_actions, 6, generator=generator)
    return {
        "linear_dense": mi.LinearReward(features),
        "linear_csr": mi.LinearReward(features.to_sparse()),  # stored as CSR
        "linear_state_action": mi.LinearReward(state_action),
        "tabular_state": mi.TabularReward(mdp.num_states),
        "tabular_state_action": mi.TabularReward(mdp.num_states, mdp.num_actions),
    }


def _mdp(kind: str, generator):
    if kind == "gridworld":  # the policies share one pattern: the solver's NumPy loop runs
        return envs.gridworld_mdp(4, 2)
    return random_mdp(6, 3, discount=0.9, generator=generator, sparse=kind == "sparse_mdp", density=0.6, num_features=2)


def _autograd(function, point):
    """``(f(x), ∇f(x))`` by autograd."""
    leaf = point.detach().clone().requires_grad_(True)
    value = function(leaf)
    if not value.requires_grad:  # a constant (the uniform prior)
        return value.detach(), torch.zeros_like(leaf)
    (grad,) = torch.autograd.grad(value, leaf, allow_unused=True)
    return value.detach(), torch.zeros_like(leaf) if grad is None else grad


# ---------------------------------------------------------------------- each piece against its own forward
@pytest.mark.parametrize(
    "model", ["linear_dense", "linear_csr", "linear_state_action", "tabular_state", "tabular_state_action"]
)
def test_each_reward_models_pull_back_and_jacobian_are_autograds_through_its_map(model, generator):
    mdp = random_mdp(5, 3, discount=0.9, generator=generator)
    reward_model = _models(mdp, generator)[model]
    weight = torch.randn(reward_model.weight.shape, generator=generator, dtype=torch.float64)
    torch.testing.assert_close(
        reward_model.reward_at(weight), torch.func.functional_call(reward_model, {"weight": weight}, ())
    )
    reward = reward_model.reward_at(weight)
    cotangent = torch.randn(reward.shape, generator=generator, dtype=torch.float64)
    leaf = weight.clone().requires_grad_()
    (expected,) = torch.autograd.grad(reward_model.reward_at(leaf), leaf, cotangent)
    torch.testing.assert_close(reward_model.pull_back(cotangent), expected, rtol=1e-13, atol=1e-13)
    jacobian = torch.autograd.functional.jacobian(reward_model.reward_at, weight)  # (*R, *w)
    flat = jacobian.reshape(*reward.shape, -1).movedim(-1, 0)
    torch.testing.assert_close(reward_model.reward_jacobian(), flat, rtol=0, atol=0)


@pytest.mark.parametrize("prior", ["gaussian", "gaussian_box", "laplace_box", "uniform"])
def test_each_priors_gradient_and_curvature_are_autograds_through_its_forward(prior, generator):
    module = PRIORS[prior](6)
    theta = torch.rand(6, generator=generator, dtype=torch.float64) * 3 - 1.5
    value, grad = _autograd(lambda t: module(t, enforce_support=False), theta)
    torch.testing.assert_close(module.log_density_gradient(theta), grad, rtol=1e-14, atol=1e-14)
    hessian = torch.autograd.functional.hessian(lambda t: module(t, enforce_support=False), theta)
    torch.testing.assert_close(torch.diag(module.log_density_curvature(theta)), hessian, rtol=1e-14, atol=1e-14)


def test_the_laplace_priors_gradient_at_its_location_is_the_subgradient_autograd_takes():
    module = mi.LaplacePrior(0.5, 0.2)
    theta = torch.tensor([0.5, 0.7, 0.3], dtype=torch.float64)
    _, grad = _autograd(lambda t: module(t), theta)
    assert torch.equal(module.log_density_gradient(theta), grad) and float(grad[0]) == 0.0


@pytest.mark.parametrize("likelihood", LIKELIHOODS)
@pytest.mark.parametrize("layout", ["state", "state_action"])
@pytest.mark.parametrize("kind", ["dense_mdp", "sparse_mdp", "gridworld"])
def test_each_likelihoods_closed_form_is_autograds_through_its_forward(likelihood, layout, kind):
    generator = torch.Generator().manual_seed(7)
    mdp = _mdp(kind, generator)
    module = LIKELIHOODS[likelihood](mdp, _demos(mdp, generator))
    shape = (mdp.num_states,) if layout == "state" else (mdp.num_states, mdp.num_actions)
    for _ in range(4):
        reward = torch.rand(shape, generator=generator, dtype=torch.float64) * 3 - 1.5
        expected, expected_grad = _autograd(module, reward)
        value, grad = module.value_and_gradient(reward)
        torch.testing.assert_close(value, expected, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(grad, expected_grad, rtol=1e-12, atol=1e-12 * max(1.0, float(expected_grad.norm())))
        alone, none = module.value_and_gradient(reward, gradient=False)
        assert none is None and float(alone) == pytest.approx(float(value), rel=1e-12, abs=1e-12)


def test_a_likelihoods_value_and_gradient_refuses_a_batch(small_mdp, generator):
    module = mi.BoltzmannLikelihood(small_mdp, _demos(small_mdp, generator))
    with pytest.raises(
        mi.errors.ArgumentError, match=r"takes one reward \(S,\) or \(S, A\); got a batch of shape \(2,\)"
    ):
        module.value_and_gradient(torch.zeros(2, 6))


@pytest.mark.parametrize("layout", ["state", "state_action"])
def test_the_boltzmann_curvature_is_autograds_hessian_through_its_forward(layout, generator):
    mdp = random_mdp(6, 3, discount=0.9, generator=generator)
    module = mi.BoltzmannLikelihood(mdp, _demos(mdp, generator), beta=2.5)
    shape = (6,) if layout == "state" else (6, 3)
    reward = torch.rand(shape, generator=generator, dtype=torch.float64) * 3 - 1.5
    expected = torch.autograd.functional.hessian(module, reward).reshape(reward.numel(), reward.numel())
    curvature = module.curvature(reward)
    basis = torch.eye(reward.numel(), dtype=torch.float64).reshape(-1, *shape)
    scale = float(expected.abs().max())
    torch.testing.assert_close(curvature.matrix(basis), expected, rtol=1e-10, atol=1e-11 * scale)
    direction = torch.randn(shape, generator=generator, dtype=torch.float64)
    product = curvature.product(direction).reshape(-1)
    torch.testing.assert_close(product, expected @ direction.reshape(-1), rtol=1e-10, atol=1e-10 * scale)


def test_the_closed_form_node_passes_gradcheck_against_finite_differences(small_mdp, generator):
    posterior = mi.LogPosterior(
        mi.LinearReward(torch.rand(6, 3, generator=generator, dtype=torch.float64)),
        mi.GaussianPrior(0.0, 1.0),
        mi.BoltzmannLikelihood(small_mdp, _demos(small_mdp, generator), beta=2.0),
    )
    function = PosteriorEvaluation(posterior).function()
    theta = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(function, (theta,), eps=1e-7, atol=1e-6)  # inside one region


# ---------------------------------------------------------------------- the whole evaluation and its dispatch
@pytest.mark.parametrize("prior", PRIORS)
@pytest.mark.parametrize(
    "model", ["linear_dense", "linear_csr", "linear_state_action", "tabular_state", "tabular_state_action"]
)
@pytest.mark.parametrize("kind", ["dense_mdp", "gridworld"])
def test_the_evaluation_equals_autograd_through_the_modules(model, prior, kind):
    generator = torch.Generator().manual_seed(3)
    mdp = _mdp(kind, generator)
    reward_model = _models(mdp, generator)[model]
    dimension = reward_model.weight.numel()
    posterior = mi.LogPosterior(
        reward_model, PRIORS[prior](dimension), LIKELIHOODS["boltzmann"](mdp, _demos(mdp, generator))
    )
    evaluation = PosteriorEvaluation(posterior)
    assert evaluation.closed_form and evaluation.second_order
    generic, function = log_posterior_function(posterior), evaluation.function()
    for _ in range(3):
        theta = torch.rand(dimension, generator=generator, dtype=torch.float64) * 3 - 1.5
        expected, expected_grad = _autograd(generic, theta)
        value, grad = _autograd(function, theta)
        torch.testing.assert_close(value, expected, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(grad, expected_grad, rtol=1e-12, atol=1e-12 * float(expected_grad.norm()))
        result = evaluation(theta)
        torch.testing.assert_close(result.log_likelihood + result.log_prior, result.log_posterior)
        hessian = torch.autograd.functional.hessian(generic, theta)
        scale = float(hessian.abs().max())
        torch.testing.assert_close(evaluation.hessian(theta), hessian, rtol=1e-10, atol=1e-11 * scale)
        vector = torch.randn(dimension, generator=generator, dtype=torch.float64)
        product = evaluation.hessian_vector_product(theta, vector)
        torch.testing.assert_close(product, hessian @ vector, rtol=1e-10, atol=1e-10 * scale * float(vector.norm()))


class _Net(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(2, 6, dtype=torch.float64)

    def forward(self):
        return torch.tanh(self.layer(torch.ones(2, dtype=torch.float64)))


class _Tempered(mi.BoltzmannLikelihood):  # a user's subclass: its forward is not the parent's
    def forward(self, reward):
        return 0.5 * super().forward(reward)


class _Shifted(mi.GaussianPrior):  # a user's subclass that changes the density, not the gradient
    def log_density(self, theta):
        return super().log_density(theta) + (theta * theta * theta).sum() / theta.numel()


@pytest.mark.parametrize(
    ("case", "forms"),
    [
        ("network", (False, True, True)),
        ("subclassed_likelihood", (True, True, False)),
        ("subclassed_prior", (True, False, True)),
        ("soft_choice", (True, True, False)),
    ],
)
def test_each_piece_without_its_own_closed_form_goes_through_autograd(case, forms, small_mdp, generator):
    demos = _demos(small_mdp, generator)
    model = _Net() if case == "network" else mi.TabularReward(6)
    prior = _Shifted(0.0, 1.0) if case == "subclassed_prior" else mi.GaussianPrior(0.0, 1.0)
    likelihood = {
        "subclassed_likelihood": lambda: _Tempered(small_mdp, demos),
        "soft_choice": lambda: mi.SoftChoiceLikelihood(small_mdp, demos),
    }.get(case, lambda: mi.BoltzmannLikelihood(small_mdp, demos))()
    posterior = mi.LogPosterior(model, prior, likelihood)
    evaluation = PosteriorEvaluation(posterior)
    assert not evaluation.generic
    assert (evaluation.reward.closed, evaluation.prior.closed, evaluation.likelihood.closed) == forms
    assert not evaluation.closed_form and not evaluation.second_order
    d = evaluation.space.dimension
    generic = log_posterior_function(posterior)
    for _ in range(3):
        theta = torch.rand(d, generator=generator, dtype=torch.float64) - 0.5
        expected, expected_grad = _autograd(generic, theta)
        result = evaluation(theta)
        torch.testing.assert_close(result.log_posterior, expected, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(result.gradient, expected_grad, rtol=1e-12, atol=1e-12)
        hessian = torch.autograd.functional.hessian(generic, theta)
        torch.testing.assert_close(evaluation.hessian(theta), (hessian + hessian.t()) / 2, rtol=1e-10, atol=1e-12)


def test_a_posterior_subclass_or_a_users_hook_is_evaluated_whole_through_autograd(small_mdp, generator):
    demos = _demos(small_mdp, generator)

    class Logged(mi.LogPosterior):  # a user's posterior: its forward is what runs
        pass

    likelihood = mi.BoltzmannLikelihood(small_mdp, demos)
    plain = mi.LogPosterior(mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), likelihood)
    assert not PosteriorEvaluation(plain).generic
    assert PosteriorEvaluation(Logged(mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), likelihood)).generic
    handle = likelihood.register_forward_hook(lambda module, args, output: None)  # a user's hook
    assert PosteriorEvaluation(plain).generic
    handle.remove()
    handle = torch.nn.modules.module.register_module_forward_pre_hook(lambda module, args: None)
    try:
        evaluation = PosteriorEvaluation(plain)
        theta = torch.rand(6, generator=generator, dtype=torch.float64)
        expected, expected_grad = _autograd(log_posterior_function(plain), theta)
        result = evaluation(theta)
        assert evaluation.generic and torch.equal(result.log_posterior, expected)
        torch.testing.assert_close(result.gradient, expected_grad, rtol=0, atol=0)
    finally:
        handle.remove()
    assert not PosteriorEvaluation(plain).generic


def test_the_closed_form_node_refuses_second_derivatives_and_a_nan_theta(small_mdp, generator):
    posterior = mi.LogPosterior(
        mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(small_mdp, _demos(small_mdp, generator))
    )
    function = PosteriorEvaluation(posterior).function()
    theta = torch.zeros(6, requires_grad=True)
    with pytest.raises(RuntimeError, match="differentiable once; take Hessians through"):
        torch.autograd.grad(function(theta), theta, create_graph=True)
    with pytest.raises(mi.errors.NonFiniteError, match="theta is not finite: 1 of its entries"):
        function(torch.tensor([0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]))


@pytest.mark.filterwarnings("ignore::torch_mapirl.errors.SamplerWarning")  # 30 draws: not mixed, on purpose
def test_nuts_draws_through_the_closed_forms_match_autograds(monkeypatch):
    """Same seed, same chain: the closed-form potential moves the sampler as autograd's does."""
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[s] for s in range(5)], [[0]] * 5)

    def draws(closed: bool):
        from torch_mapirl.inference import _potential

        if not closed:
            monkeypatch.setattr(
                _potential, "PosteriorEvaluation", functools.partial(PosteriorEvaluation, closed_forms=False)
            )
        posterior = mi.LogPosterior(
            mi.LinearReward(mdp, torch.tensor([0.5, 0.5])),
            mi.GaussianPrior(0.0, 1.0),
            mi.BoltzmannLikelihood(mdp, demos),
        )
        samples = mi.sample_posterior(posterior, 30, warmup_steps=30, num_chains=1, generator=0, progress=False)
        monkeypatch.undo()
        return samples.samples

    torch.testing.assert_close(draws(True), draws(False), rtol=1e-9, atol=1e-9)
