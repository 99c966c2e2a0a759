"""The lean evaluation (one autograd node) equals the generic path, and NUTS uses it."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import envs
from torch_mapirl._lean import LeanEvaluator, lean_hessian, lean_log_posterior
from torch_mapirl.inference import log_posterior_function

PRIORS = {  # of the dimension d of θ
    "none": lambda d: None,
    "gaussian": lambda d: mi.GaussianPrior(0.1, 0.5),
    "gaussian_box": lambda d: mi.GaussianPrior(torch.linspace(-0.2, 0.2, d), 0.5, -2.0, 2.0),
    "laplace_box": lambda d: mi.LaplacePrior(0.0, torch.linspace(0.2, 0.4, d), -2.0, 2.0),
    "uniform": lambda d: mi.UniformPrior(-2.0, 2.0),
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


@pytest.mark.parametrize("prior", PRIORS)
@pytest.mark.parametrize(
    "model", ["linear_dense", "linear_csr", "linear_state_action", "tabular_state", "tabular_state_action"]
)
@pytest.mark.parametrize(("kind", "aggregate"), [("dense_mdp", "sum"), ("sparse_mdp", "mean"), ("gridworld", "sum")])
def test_lean_value_and_gradient_equal_the_generic_path(model, prior, aggregate, kind):
    generator = torch.Generator().manual_seed(3)
    if kind == "gridworld":  # the policies share one pattern: the solver's NumPy loop runs
        mdp = envs.gridworld_mdp(4, 2)
    else:
        mdp = random_mdp(6, 3, discount=0.9, generator=generator, sparse=kind == "sparse_mdp", density=0.6)
    reward_model = _models(mdp, generator)[model]
    likelihood = mi.BoltzmannLikelihood(mdp, _demos(mdp, generator), beta=2.5, aggregate=aggregate)
    dimension = sum(p.numel() for p in reward_model.parameters())
    posterior = mi.LogPosterior(reward_model, PRIORS[prior](dimension), likelihood)
    generic, lean = log_posterior_function(posterior), lean_log_posterior(posterior)
    for _ in range(5):
        theta = (torch.rand(dimension, generator=generator) * 3 - 1.5).requires_grad_()
        expected = generic(theta)
        (expected_grad,) = torch.autograd.grad(expected, theta)
        value = lean(theta)
        (grad,) = torch.autograd.grad(value, theta)
        torch.testing.assert_close(value, expected.detach(), rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(grad, expected_grad, rtol=1e-12, atol=1e-12 * float(expected_grad.norm()))


def test_other_pieces_keep_the_generic_path(small_mdp, generator):
    demos = _demos(small_mdp, generator)

    class Tempered(mi.BoltzmannLikelihood):  # a user's subclass: its forward may differ
        pass

    subclass = mi.LogPosterior(mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), Tempered(small_mdp, demos))
    network = mi.LogPosterior(_Net(), None, mi.BoltzmannLikelihood(small_mdp, demos))
    assert lean_log_posterior(subclass) is None and lean_log_posterior(network) is None
    assert not LeanEvaluator.supports(subclass)

    class Logged(mi.LogPosterior):  # a user's posterior: its forward is what runs
        pass

    likelihood = mi.BoltzmannLikelihood(small_mdp, demos)
    plain = mi.LogPosterior(mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), likelihood)
    assert LeanEvaluator.supports(plain)
    assert not LeanEvaluator.supports(Logged(mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), likelihood))
    handle = likelihood.register_forward_hook(lambda module, args, output: None)  # a user's hook
    assert not LeanEvaluator.supports(plain)
    handle.remove()
    handle = torch.nn.modules.module.register_module_forward_pre_hook(lambda module, args: None)
    try:
        assert not LeanEvaluator.supports(plain)
    finally:
        handle.remove()
    assert LeanEvaluator.supports(plain)


class _Net(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(1, 6, dtype=torch.float64)

    def forward(self):
        return self.layer(torch.ones(1, dtype=torch.float64))


def test_the_lean_node_refuses_second_derivatives_and_a_nan_theta(small_mdp, generator):
    posterior = mi.LogPosterior(
        mi.TabularReward(6), mi.GaussianPrior(0.0, 1.0), mi.BoltzmannLikelihood(small_mdp, _demos(small_mdp, generator))
    )
    lean = lean_log_posterior(posterior)
    theta = torch.zeros(6, requires_grad=True)
    with pytest.raises(RuntimeError, match="differentiable once; take Hessians through"):
        torch.autograd.grad(lean(theta), theta, create_graph=True)
    with pytest.raises(mi.errors.NonFiniteError, match="theta is not finite: 1 of its entries"):
        lean(torch.tensor([0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]))


@pytest.mark.filterwarnings("ignore::torch_mapirl.errors.SamplerWarning")  # 30 draws: not mixed, on purpose
def test_nuts_draws_through_the_lean_path_match_the_generic_path(monkeypatch):
    """Same seed, same chain: the lean potential moves the sampler as the generic one does."""
    mdp = envs.chain_mdp()
    demos = mi.Demonstrations([[s] for s in range(5)], [[0]] * 5)

    def draws(lean: bool):
        from torch_mapirl.inference import _potential

        if not lean:
            monkeypatch.setattr(_potential, "lean_path_applies", lambda *_: False)
        posterior = mi.LogPosterior(
            mi.LinearReward(mdp, torch.tensor([0.5, 0.5])),
            mi.GaussianPrior(0.0, 1.0),
            mi.BoltzmannLikelihood(mdp, demos),
        )
        samples = mi.sample_posterior(posterior, 30, warmup_steps=30, num_chains=1, generator=0, progress=False)
        monkeypatch.undo()
        return samples.samples

    torch.testing.assert_close(draws(True), draws(False), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("prior", ["none", "gaussian_box", "laplace_box", "uniform"])
@pytest.mark.parametrize("model", ["linear_dense", "linear_csr", "linear_state_action", "tabular_state_action"])
@pytest.mark.parametrize("kind", ["dense_mdp", "gridworld"])
def test_lean_hessian_and_its_products_equal_the_generic_paths(model, prior, kind):
    generator = torch.Generator().manual_seed(5)
    mdp = envs.gridworld_mdp(4, 2) if kind == "gridworld" else random_mdp(6, 3, discount=0.9, generator=generator)
    reward_model = _models(mdp, generator)[model]
    likelihood = mi.BoltzmannLikelihood(mdp, _demos(mdp, generator), beta=2.5)
    dimension = sum(p.numel() for p in reward_model.parameters())
    posterior = mi.LogPosterior(reward_model, PRIORS[prior](dimension), likelihood)
    evaluator = LeanEvaluator(posterior)
    for _ in range(3):
        theta = torch.rand(dimension, generator=generator) * 3 - 1.5
        expected = torch.autograd.functional.hessian(log_posterior_function(posterior), theta)
        scale = float(expected.abs().max())
        torch.testing.assert_close(evaluator.hessian(theta), expected, rtol=1e-10, atol=1e-11 * scale)
        vector = torch.randn(dimension, generator=generator)
        product = evaluator.hessian_vector_product(theta, vector)
        torch.testing.assert_close(product, expected @ vector, rtol=1e-10, atol=1e-10 * scale * float(vector.norm()))


LIKELIHOODS = {
    "policy_matching": lambda mdp, demos: mi.PolicyMatchingLikelihood(mdp, demos, beta=3.0, policy_beta=2.0),
    "value_q1": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=2.0, power=1),
    "value_q2": lambda mdp, demos: mi.ValueLikelihood(mdp, demos, beta=2.0, power=2, aggregate="mean"),
    "game": lambda mdp, demos: mi.GameLikelihood(mdp, demos, beta=2.0),
    "maxent": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=2.0),
    "maxent_infinite": lambda mdp, demos: mi.MaxEntLikelihood(mdp, demos, beta=2.0, horizon="infinite"),
}


@pytest.mark.parametrize("likelihood", LIKELIHOODS)
@pytest.mark.parametrize("prior", ["none", "laplace_box"])
@pytest.mark.parametrize("model", ["linear_dense", "linear_csr", "tabular_state", "tabular_state_action"])
@pytest.mark.parametrize("kind", ["dense_mdp", "gridworld"])
def test_every_other_likelihood_has_the_generic_value_and_gradient(likelihood, model, prior, kind):
    generator = torch.Generator().manual_seed(7)
    if kind == "gridworld":
        mdp = envs.gridworld_mdp(4, 2)
    else:
        mdp = random_mdp(6, 3, discount=0.9, generator=generator, num_features=2)
    reward_model = _models(mdp, generator)[model]
    dimension = sum(p.numel() for p in reward_model.parameters())
    posterior = mi.LogPosterior(
        reward_model, PRIORS[prior](dimension), LIKELIHOODS[likelihood](mdp, _demos(mdp, generator))
    )
    assert LeanEvaluator.supports(posterior)
    generic, evaluator = log_posterior_function(posterior), LeanEvaluator(posterior)
    for _ in range(4):
        theta = (torch.rand(dimension, generator=generator) * 3 - 1.5).requires_grad_()
        expected = generic(theta)
        (expected_grad,) = torch.autograd.grad(expected, theta)
        value, grad, log_likelihood, _ = evaluator(theta.detach())
        torch.testing.assert_close(value, expected.detach(), rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(grad, expected_grad, rtol=1e-12, atol=1e-12 * max(1.0, float(expected_grad.norm())))
        assert float(evaluator.log_likelihood(theta.detach())) == pytest.approx(float(log_likelihood), rel=1e-12)
    assert lean_hessian(posterior, theta.detach()) is None  # second order: the generic path
