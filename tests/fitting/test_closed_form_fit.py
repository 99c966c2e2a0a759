"""``fit_map`` on the closed forms (value and gradient in one pass) ends where the autograd path ends."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.fitting import _objective

PRIORS = {
    "gaussian_box": lambda: mi.GaussianPrior(0.0, 0.1, -1.0, 1.0),
    "laplace_box": lambda: mi.LaplacePrior(0.0, 0.2, -1.0, 1.0),
    "uniform": lambda: mi.UniformPrior(-1.0, 1.0),
    "gaussian": lambda: mi.GaussianPrior(0.0, 0.5),
}


def _posterior(model: str, prior: str) -> mi.LogPosterior:
    generator = torch.Generator().manual_seed(0)
    mdp = envs.gridworld_mdp(6, 2)
    weight = envs.sample_gridworld_weights(mdp.num_features, generator)
    expert = mi.policy_iteration(mdp, mdp.linear_reward(weight)).policy
    demos = mi.Demonstrations.sample(mdp, expert, 6, 20, generator)
    reward_model = {
        "linear": lambda: mi.LinearReward(mdp, torch.zeros(mdp.num_features)),
        "linear_csr": lambda: mi.LinearReward(mdp.features.to_sparse_csr()),
        "tabular": lambda: mi.TabularReward(mdp.num_states),
    }[model]()
    return mi.LogPosterior(reward_model, PRIORS[prior](), mi.BoltzmannLikelihood(mdp, demos, beta=10.0))


def _fit(posterior, lean: bool, monkeypatch) -> mi.MAPResult:
    with monkeypatch.context() as patch:
        if not lean:
            patch.setattr(_objective, "_evaluation_of", lambda posterior, parameters: None)
        return mi.fit_map(posterior, max_steps=300)


@pytest.mark.parametrize("prior", PRIORS)
@pytest.mark.parametrize("model", ["linear", "linear_csr", "tabular"])
def test_the_closed_form_fit_reaches_the_autograd_fits_maximum(model, prior, monkeypatch):
    lean, generic = (
        _fit(_posterior(model, prior), True, monkeypatch),
        _fit(_posterior(model, prior), False, monkeypatch),
    )
    kinked = prior == "laplace_box" and model == "tabular"
    if not kinked:
        assert lean.status == generic.status and lean.steps == generic.steps, (lean, generic)
    # The paths differ by rounding only (values and gradients agree to 1e-12, tests/test_evaluation.py).
    # A Laplace prior's kink at 0 on every coordinate of a tabular reward makes the end point
    # sensitive to it: there the two fits stop up to 3e-5 apart (relative) in log posterior.
    rtol, atol = (1e-4, 1e-2) if kinked else (1e-8, 1e-5)
    scale = max(1.0, abs(generic.log_posterior))
    assert abs(lean.log_posterior - generic.log_posterior) <= rtol * scale
    assert abs(lean.log_likelihood - generic.log_likelihood) <= 10 * rtol * scale
    torch.testing.assert_close(lean.weight, generic.weight, rtol=0, atol=atol)


def test_the_fit_evaluates_in_closed_form_what_the_pieces_state_and_the_modules_otherwise():
    posterior = _posterior("linear", "gaussian_box")
    parameters = [posterior.reward_model.weight]
    assert _objective._evaluation_of(posterior, parameters).closed_form

    class Scaled(mi.GaussianPrior):  # a user's prior: autograd differentiates it, the likelihood stays closed
        pass

    custom = mi.LogPosterior(posterior.reward_model, Scaled(0.0, 0.1), posterior.likelihood)
    evaluation = _objective._evaluation_of(custom, parameters)
    assert not evaluation.prior.closed and evaluation.likelihood.closed and evaluation.reward.closed
    learnable = mi.LogPosterior(posterior.reward_model, mi.GaussianPrior(0.0, 0.1), posterior.likelihood)
    learnable.extra = torch.nn.Parameter(torch.ones(1))  # a second trainable parameter: the module's own forward
    assert _objective._evaluation_of(learnable, parameters) is None

    class Logged(mi.LogPosterior):  # a user's posterior: its forward is what the fit runs
        pass

    assert _objective._evaluation_of(Logged(posterior.reward_model, None, posterior.likelihood), parameters) is None
