"""Priors: densities against torch.distributions, truncation, sampling and validation."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn
from torch.distributions import Distribution, constraints

import torch_mapirl as mi


def test_gaussian_density_matches_torch_distributions():
    prior = mi.GaussianPrior(loc=torch.tensor([0.0, 1.0]), scale=torch.tensor([0.5, 2.0]))
    theta = torch.tensor([0.3, -1.0])
    expected = torch.distributions.Normal(prior.loc, prior.scale).log_prob(theta).sum()
    torch.testing.assert_close(prior(theta), expected)


def test_truncated_gaussian_is_normalized_and_infinite_outside():
    prior = mi.GaussianPrior(0.0, 0.5, -1.0, 1.0)
    grid = torch.linspace(-1, 1, 20001)
    mass = torch.trapezoid(prior(grid[:, None], event_dim=1).exp(), grid)  # 20 001 one-coordinate θ in one call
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
    with pytest.raises(mi.errors.ArgumentError, match=message):
        make()


def test_shape_mismatch_and_bad_truncation(generator):
    prior = mi.GaussianPrior(torch.zeros(3), 1.0)
    with pytest.raises(
        mi.errors.ArgumentError, match=r"theta of shape \(4,\) does not match prior loc of shape \(3,\)"
    ):
        prior(torch.zeros(4))
    with pytest.raises(mi.errors.ArgumentError, match="truncation must be one of"):
        prior.sample((3,), generator, truncation="fold")


# boxed and unboxed, scalar and per-coordinate hyperparameters; θ is drawn in [-1.5, 1.5]³, so partly outside the boxes
PRIORS = {
    "gaussian": lambda: mi.GaussianPrior(torch.tensor([0.0, 0.5, -0.3]), torch.tensor([0.5, 1.0, 2.0])),
    "gaussian-box": lambda: mi.GaussianPrior(0.2, 0.7, -1.0, torch.tensor([1.0, 0.5, 1.2])),
    "laplace": lambda: mi.LaplacePrior(torch.tensor([0.0, 0.5, -0.3]), 0.8),
    "laplace-box": lambda: mi.LaplacePrior(0.1, torch.tensor([0.5, 1.0, 2.0]), torch.tensor([-1.0, -0.5, 0.0]), 1.0),
    "uniform-box": lambda: mi.UniformPrior(torch.tensor([-1.0, -0.5, 0.0]), torch.tensor([1.0, 0.5, 1.2])),
}


def _thetas(shape=(64, 3)) -> torch.Tensor:
    thetas = 3 * torch.rand(shape, generator=torch.Generator().manual_seed(7), dtype=torch.float64) - 1.5
    thetas[0] = torch.tensor([-1.0, 0.5, 0.0])  # on the bounds: inside (the box is closed)
    return thetas


@pytest.mark.parametrize("name", PRIORS)
@pytest.mark.parametrize("enforce_support", [True, False])
def test_batched_log_density_equals_the_loop_over_single_theta(name, enforce_support):
    prior, thetas = PRIORS[name](), _thetas()
    loop = torch.stack([prior(theta, enforce_support=enforce_support) for theta in thetas])
    batched = prior(thetas, enforce_support=enforce_support, event_dim=1)
    assert batched.shape == (64,) and batched.dtype == torch.float64
    torch.testing.assert_close(batched, loop, rtol=0, atol=1e-12)
    summed = prior.log_prob(thetas, enforce_support=enforce_support).sum(-1)
    torch.testing.assert_close(summed, loop, rtol=0, atol=1e-12)
    inside = torch.stack([prior.contains(theta) for theta in thetas])
    assert torch.equal(prior.contains(thetas, event_dim=1), inside)
    if enforce_support and prior.bounds is not None:
        assert 0 < int(inside.sum()) < 64 and bool(torch.isinf(loop[~inside]).all())
    cube = _thetas((4, 5, 3))  # event_dim=2: each (5, 3) slice is one θ, as prior(slice) reads it
    loop = torch.stack([prior(theta, enforce_support=enforce_support) for theta in cube])
    torch.testing.assert_close(prior(cube, enforce_support=enforce_support, event_dim=2), loop, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", PRIORS)
@pytest.mark.parametrize("enforce_support", [True, False])
def test_gradients_of_the_batched_form_match_the_loop(name, enforce_support):
    prior, thetas = PRIORS[name](), _thetas().requires_grad_()
    batched = prior(thetas, enforce_support=enforce_support, event_dim=1)
    if name.startswith("uniform"):  # a constant density: no graph, in either form
        assert not batched.requires_grad and not prior(thetas[0], enforce_support=enforce_support).requires_grad
        return
    batched.sum().backward()
    for theta, grad in zip(thetas.detach(), thetas.grad, strict=True):
        single = theta.clone().requires_grad_()
        prior(single, enforce_support=enforce_support).backward()
        torch.testing.assert_close(grad, single.grad, rtol=0, atol=1e-12)


def test_log_prob_is_torch_distributions_per_coordinate():
    loc, scale, low, high = torch.tensor([0.0, 0.5, -0.3]), torch.tensor([0.5, 1.0, 2.0]), -1.0, 1.0
    thetas = _thetas()
    inside = (thetas >= low) & (thetas <= high)
    for prior, torch_distribution in [
        (mi.GaussianPrior(loc, scale, low, high), torch.distributions.Normal(loc, scale)),
        (mi.LaplacePrior(loc, scale, low, high), torch.distributions.Laplace(loc, scale)),
    ]:
        mass = torch_distribution.cdf(torch.tensor(high)) - torch_distribution.cdf(torch.tensor(low))
        smooth = torch_distribution.log_prob(thetas) - mass.log()
        torch.testing.assert_close(prior.log_prob(thetas, enforce_support=False), smooth)
        torch.testing.assert_close(prior.log_prob(thetas), smooth.masked_fill(~inside, -math.inf))
        unboxed = type(prior)(loc, scale)
        torch.testing.assert_close(unboxed.log_prob(thetas), torch_distribution.log_prob(thetas))
    uniform = mi.UniformPrior(low, high)
    expected = torch.distributions.Uniform(low, high).log_prob(thetas.clamp(low, high)).masked_fill(~inside, -math.inf)
    torch.testing.assert_close(uniform.log_prob(thetas), expected)
    assert mi.GaussianPrior(loc, 1.0).log_prob(torch.tensor(0.0)).shape == (
        3,
    )  # shape: value broadcast with batch_shape


@pytest.mark.parametrize("name", PRIORS)
def test_priors_are_distributions_and_modules(name):
    prior = PRIORS[name]()
    assert isinstance(prior, Distribution) and isinstance(prior, nn.Module) and isinstance(prior, mi.Prior)
    assert prior.batch_shape == (3,) and prior.event_shape == ()
    names = {"loc", "scale"} if name.split("-")[0] != "uniform" else set()
    assert set(prior.arg_constraints) == names | ({"low", "high"} if prior.bounds is not None else set())
    for argument, constraint in prior.arg_constraints.items():
        assert bool(constraint.check(getattr(prior, argument)).all()), argument
    if "scale" in names:
        assert (
            prior.arg_constraints["scale"] is constraints.positive and prior.arg_constraints["loc"] is constraints.real
        )
    thetas = _thetas()
    if prior.bounds is None:
        assert prior.support is constraints.real
    else:
        assert isinstance(prior.support, constraints.interval)
        assert prior.support.lower_bound is prior.low and prior.support.upper_bound is prior.high
        assert torch.equal(prior.support.check(thetas).all(-1), prior.contains(thetas, event_dim=1))
    assert prior.sample(generator=torch.Generator().manual_seed(0)).shape == prior.batch_shape
    assert prior.sample((10, 3), torch.Generator().manual_seed(0)).shape == (10, 3)


def test_validation_is_off_so_points_outside_the_box_are_minus_infinity():
    assert Distribution._validate_args  # torch's default (python without -O) would raise on out-of-support values
    prior = mi.GaussianPrior(0.0, 1.0, -1.0, 1.0)
    assert prior.log_prob(torch.tensor([2.0])).item() == -math.inf
    assert prior(torch.tensor([[2.0], [0.0]]), event_dim=1)[0].item() == -math.inf
    assert prior(torch.tensor(2.0), event_dim=0).item() == -math.inf


def test_batched_form_moves_with_the_module_and_follows_changed_hyperparameters():
    prior, thetas = PRIORS["gaussian-box"](), _thetas()
    first = prior(thetas, event_dim=1)
    prior.loc.add_(0.3)  # in place: the cached normalizer is recomputed
    assert not torch.equal(prior(thetas, event_dim=1), first)
    torch.testing.assert_close(prior(thetas, event_dim=1), torch.stack([prior(theta) for theta in thetas]))
    low = prior.to(torch.float32)(thetas.float(), event_dim=1)
    assert low.dtype == torch.float32
    torch.testing.assert_close(low, torch.stack([prior(theta) for theta in thetas.float()]))
    torch.testing.assert_close(prior(thetas.numpy(), event_dim=1), prior(thetas, event_dim=1))


@pytest.mark.parametrize("event_dim", [3, -1, True, 1.0])
def test_bad_event_dim(event_dim):
    with pytest.raises(mi.errors.ArgumentError, match="event_dim must be an int from 0 to 2"):
        mi.GaussianPrior(0.0, 1.0)(torch.zeros(4, 3), event_dim=event_dim)
    with pytest.raises(
        mi.errors.ArgumentError, match=r"theta of shape \(4, 2\) does not match prior loc of shape \(3,\)"
    ):
        mi.GaussianPrior(torch.zeros(3), 1.0)(torch.zeros(4, 2), event_dim=1)
