"""Priors: densities against torch.distributions, truncation, sampling and validation."""

from __future__ import annotations

import math

import pytest
import torch

import torch_mapirl as mi


def test_gaussian_density_matches_torch_distributions():
    prior = mi.GaussianPrior(loc=torch.tensor([0.0, 1.0]), scale=torch.tensor([0.5, 2.0]))
    theta = torch.tensor([0.3, -1.0])
    expected = torch.distributions.Normal(prior.loc, prior.scale).log_prob(theta).sum()
    torch.testing.assert_close(prior(theta), expected)


def test_truncated_gaussian_is_normalized_and_infinite_outside():
    prior = mi.GaussianPrior(0.0, 0.5, -1.0, 1.0)
    grid = torch.linspace(-1, 1, 20001)
    mass = torch.trapezoid(torch.stack([prior(x[None]).exp() for x in grid]), grid)
    assert float(mass) == pytest.approx(1.0, abs=1e-6)
    assert prior(torch.tensor([1.5])) == -math.inf
    assert math.isfinite(float(prior(torch.tensor([1.5]), enforce_support=False)))
    assert bool(prior.contains(torch.tensor([0.2, -0.9]))) and not bool(prior.contains(torch.tensor([2.0])))


def test_laplace_and_uniform():
    laplace = mi.LaplacePrior(0.5, 2.0)
    theta = torch.tensor([0.0, 3.0])
    expected = torch.distributions.Laplace(0.5, 2.0).log_prob(theta).sum()
    torch.testing.assert_close(laplace(theta), expected)
    at_loc = torch.tensor([0.5], requires_grad=True)
    laplace(at_loc).backward()
    assert at_loc.grad.item() == 0.0
    uniform = mi.UniformPrior(-1.0, 1.0)
    torch.testing.assert_close(uniform(torch.zeros(3)), torch.tensor(-3 * math.log(2.0)))
    assert uniform(torch.tensor([0.0, 1.01])) == -math.inf
    assert uniform.bounds[0].item() == -1.0


def test_gradients_are_the_untruncated_ones():
    prior = mi.GaussianPrior(0.0, 0.1, -1.0, 1.0)
    theta = torch.tensor([0.05, -0.2], requires_grad=True)
    prior(theta).backward()
    torch.testing.assert_close(theta.grad, -theta.detach() / 0.01)


def test_sampling_truncation_modes(generator):
    prior = mi.GaussianPrior(0.0, 1.0, -1.0, 1.0)
    rejected = prior.sample((20000,), generator)
    clipped = prior.sample((20000,), generator, truncation="clip")
    assert rejected.abs().max() <= 1 and (rejected.abs() == 1).sum() == 0
    assert (clipped.abs() == 1).sum() > 5000
    laplace = mi.LaplacePrior(0.0, 1.0, -0.5, 0.5).sample((5000,), generator)
    assert laplace.abs().max() <= 0.5
    again = mi.GaussianPrior(0.0, 1.0, -1.0, 1.0).sample((10,), torch.Generator().manual_seed(3))
    assert torch.equal(again, mi.GaussianPrior(0.0, 1.0, -1.0, 1.0).sample((10,), torch.Generator().manual_seed(3)))
    uniform = mi.UniformPrior(torch.tensor([0.0, 10.0]), torch.tensor([1.0, 11.0])).sample((2,), generator)
    assert bool(((uniform[0] >= 0) & (uniform[0] <= 1)).all()) and bool((uniform[1] >= 10).all())


def test_buffers_move_with_the_module():
    prior = mi.GaussianPrior(0.0, 0.1, -1.0, 1.0).to(torch.float32)
    assert prior.loc.dtype == torch.float32 and prior.low.dtype == torch.float32
    assert set(dict(prior.named_buffers())) == {"loc", "scale", "low", "high"}


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: mi.GaussianPrior(0.0, 0.0), "scale = 0.0 must be > 0"),
        (lambda: mi.GaussianPrior(0.0, torch.tensor([1.0, -1.0])), r"scale\[1\] = -1.0 must be > 0"),
        (lambda: mi.LaplacePrior(float("nan"), 1.0), "loc = nan is not finite"),
        (lambda: mi.UniformPrior(1.0, 1.0), "low = 1.0 must be < high = 1.0"),
        (lambda: mi.UniformPrior(torch.tensor([0.0, 2.0]), 1.0), r"low\[1\] = 2.0 must be < high\[1\] = 1.0"),
        (lambda: mi.GaussianPrior(0.0, 1.0, low=-1.0), "give both low and high"),
        (lambda: mi.UniformPrior(0.0, float("inf")), "high = inf is not finite"),
    ],
)
def test_bad_hyperparameters(make, message):
    with pytest.raises(mi.ArgumentError, match=message):
        make()


def test_shape_mismatch_and_bad_truncation(generator):
    prior = mi.GaussianPrior(torch.zeros(3), 1.0)
    with pytest.raises(mi.ArgumentError, match=r"theta of shape \(4,\) does not match prior loc of shape \(3,\)"):
        prior(torch.zeros(4))
    with pytest.raises(mi.ArgumentError, match="truncation must be one of"):
        prior.sample((3,), generator, truncation="fold")
