"""``Φ w`` with CSR features under autograd and torch.func: gradients, vmap, Jacobians, Hessians."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs
from torch_mapirl.mdp import csr


def _problem():
    mdp = envs.gridworld_mdp(4, 2)  # CSR state features, K = 4
    demos = mi.Demonstrations(torch.tensor([[0, 1, 2, 6]]), torch.tensor([[0, 1, 0, 3]]))
    return mdp, mi.BoltzmannLikelihood(mdp, demos, beta=2.0)


def test_the_product_and_its_derivatives_pass_gradcheck():
    mdp, _ = _problem()
    features = mdp.features
    dense = features.to_dense()
    for shape in [(4,), (4, 3)]:
        x = torch.randn(*shape, dtype=torch.float64, requires_grad=True, generator=torch.Generator().manual_seed(0))
        torch.testing.assert_close(csr.product(features, x), dense @ x)
        assert torch.autograd.gradcheck(lambda x: csr.product(features, x), (x,))
        assert torch.autograd.gradgradcheck(lambda x: csr.product(features, x) ** 2, (x,))


def test_torch_func_grad_vmap_and_jacrev_through_csr_features():
    mdp, likelihood = _problem()
    weights = torch.randn(3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1))

    def log_likelihood(w):
        return likelihood(mdp.linear_reward(w))

    reference = []
    for w in weights:
        point = w.clone().requires_grad_(True)
        reference.append(torch.autograd.grad(log_likelihood(point), point)[0])
    torch.testing.assert_close(torch.func.grad(log_likelihood)(weights[0]), reference[0])
    torch.testing.assert_close(torch.func.vmap(torch.func.grad(log_likelihood))(weights), torch.stack(reference))
    torch.testing.assert_close(torch.func.jacrev(mdp.linear_reward)(weights[0]), mdp.features.to_dense())
    model = mi.LinearReward(mdp)
    through_model = torch.func.grad(lambda w: likelihood(torch.func.functional_call(model, {"weight": w}, ())))
    torch.testing.assert_close(through_model(weights[0]), reference[0])


# torch's forward-mode AD loads its jvp decompositions through torch.jit.script, which warns
@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_the_hessian_through_csr_features_matches_double_backward():
    mdp, likelihood = _problem()
    w = torch.randn(4, dtype=torch.float64, generator=torch.Generator().manual_seed(2))

    def log_likelihood(w):
        return likelihood(mdp.linear_reward(w))

    expected = torch.autograd.functional.hessian(log_likelihood, w)
    torch.testing.assert_close(torch.func.hessian(log_likelihood)(w), expected)
