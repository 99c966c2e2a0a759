"""Box-aware optimizers: projected gradient with Armijo steps, and L-BFGS that switches to it."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from mapirl_paper import build_posterior, make_problem
from torch_mapirl.fitting._projected import BoundedLBFGS, ProjectedGradient


def _quadratic(parameter, target):
    def closure():
        parameter.grad = None
        loss = ((parameter - target) ** 2).sum()
        loss.backward()
        return loss.detach()

    return closure


def test_projected_gradient_reaches_the_clipped_minimum():
    parameter = torch.nn.Parameter(torch.zeros(3))
    target = torch.tensor([2.0, -0.5, -3.0])
    bounds = [(torch.full((3,), -1.0), torch.full((3,), 1.0))]
    optimizer = ProjectedGradient([parameter], lr=10.0, bounds=bounds)
    closure = _quadratic(parameter, target)
    losses = [float(closure())]
    for _ in range(30):
        losses.append(optimizer.step(closure))
    torch.testing.assert_close(parameter.detach(), torch.tensor([1.0, -0.5, -1.0]))
    assert all(b <= a + 1e-12 for a, b in zip(losses, losses[1:], strict=False))  # monotone


def test_bounded_lbfgs_stays_lbfgs_inside_and_switches_at_the_box():
    parameter = torch.nn.Parameter(torch.zeros(2))
    bounds = [(torch.full((2,), -1.0), torch.full((2,), 1.0))]
    inside = BoundedLBFGS([parameter], bounds)
    closure = _quadratic(parameter, torch.tensor([0.3, -0.2]))
    for _ in range(5):
        inside.step(closure)
    assert not inside.switched
    torch.testing.assert_close(parameter.detach(), torch.tensor([0.3, -0.2]))
    parameter.data.zero_()
    outside = BoundedLBFGS([parameter], bounds)
    closure = _quadratic(parameter, torch.tensor([5.0, 0.0]))
    for _ in range(20):
        outside.step(closure)
        with torch.no_grad():
            parameter.clamp_(-1.0, 1.0)  # fit_map projects after every step
    assert outside.switched
    torch.testing.assert_close(parameter.detach(), torch.tensor([1.0, 0.0]))


def test_uniform_prior_map_uses_the_box_and_resumes_bit_for_bit(tmp_path):
    def posterior():
        return build_posterior(make_problem("gridworld", size=8, block=4, seed=3), "boltzmann", "uniform", beta=20.0)

    full = mi.fit_map(posterior(), max_steps=40, rtol=None, gtol=None)
    path = tmp_path / "fit.pt"
    mi.fit_map(posterior(), max_steps=15, rtol=None, gtol=None, checkpoint=path)
    resumed = mi.fit_map(posterior(), max_steps=40, rtol=None, gtol=None, checkpoint=path)
    assert torch.equal(resumed.weight, full.weight) and resumed.history == full.history
    assert bool((full.weight.abs() <= 1).all()) and float(full.weight.abs().max()) == 1.0


def test_arguments():
    parameter = torch.nn.Parameter(torch.zeros(2))
    with pytest.raises(mi.errors.ArgumentError, match="lr must be a finite number > 0"):
        ProjectedGradient([parameter], lr=0.0)
    with pytest.raises(mi.errors.ArgumentError, match="needs a closure"):
        ProjectedGradient([parameter]).step(None)
    with pytest.raises(mi.errors.ArgumentError, match="one \\(low, high\\) per parameter"):
        ProjectedGradient([parameter], bounds=[])
