"""The location-scale priors: Gaussian and Laplace, each optionally truncated to a box."""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torch.distributions import constraints

from torch_mapirl.priors._priors import Prior, _buffer, _check_positive
from torch_mapirl.priors._truncated import sample_truncated_normal, truncate

__all__ = ["GaussianPrior", "LaplacePrior"]


class _LocationScalePrior(Prior):
    """Shared construction of the location-scale priors."""

    def __init__(self, loc, scale, low, high) -> None:
        super().__init__(low, high)
        self.register_buffer("loc", _buffer(loc, "loc"))
        scale = _buffer(scale, "scale")
        _check_positive(scale, "scale")
        self.register_buffer("scale", scale)

    @property
    def arg_constraints(self) -> dict[str, constraints.Constraint]:
        """``loc`` real, ``scale`` positive, and the box's ``low`` and ``high`` real when there is one."""
        return {"loc": constraints.real, "scale": constraints.positive, **super().arg_constraints}

    @property
    def mean(self) -> Tensor:
        """``loc`` without a box (a truncated prior's mean is not stated)."""
        return self.loc.clone() if self.low is None else self._unstated("mean of a truncated prior")

    def extra_repr(self) -> str:
        box = "" if self.low is None else f", low={self.low.tolist()}, high={self.high.tolist()}"
        return f"loc={self.loc.tolist()}, scale={self.scale.tolist()}{box}"


class GaussianPrior(_LocationScalePrior):
    """``N(loc, scale²)`` per coordinate, optionally truncated to ``[low, high]``.

    Args:
        loc (float | Tensor): Mean.
        scale (float | Tensor): Standard deviation (> 0). The paper's "variance 0.1" is read as
            ``scale = 0.1`` because Table 2's error scale ≈ 0.1·√d matches it (docs/math.md, Gaussian).
        low (float | Tensor | None): Optional lower bound of the truncation box.
        high (float | Tensor | None): Optional upper bound.
    """

    def __init__(self, loc=0.0, scale=1.0, low=None, high=None) -> None:
        super().__init__(loc, scale, low, high)

    def log_density(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``log N(θ; loc, scale²)``."""
        return self.log_kernel(theta) - torch.log(self.scale) - 0.5 * math.log(2 * math.pi)

    def log_kernel(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``−½((θ − loc)/scale)²``."""
        z = (theta - self.loc) / self.scale
        return -0.5 * z * z

    def log_density_gradient(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``−(θ − loc)/scale²``."""
        return -((theta - self.loc) / self.scale) / self.scale

    def log_density_curvature(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``−1/scale²``, broadcast to ``theta``."""
        return (-1.0 / (self.scale * self.scale)).to(theta.dtype).expand(theta.shape)

    def coordinate_log_normalizer(self) -> Tensor:
        """Per-coordinate ``log P(low ≤ x ≤ high)`` for ``x ~ N(loc, scale²)``."""
        normal = torch.distributions.Normal(self.loc, self.scale)
        return torch.log(normal.cdf(self.high) - normal.cdf(self.low))

    def sample(self, shape=None, generator=None, *, truncation: str = "reject") -> Tensor:
        """Draw θ of ``shape``, truncated to the box when there is one.

        Args:
            shape (Sequence[int] | None): The shape; ``None``: [`batch_shape`][torch_mapirl.priors.Prior.batch_shape].
            generator (torch.Generator | None): Source of randomness.
            truncation: ``"reject"`` (redraw outside the box) or ``"clip"``.
        """
        shape, generator = self._draw_arguments(shape, generator, truncation)
        if self.low is None:
            noise = torch.randn(shape, generator=generator, dtype=self.loc.dtype, device=self.loc.device)
            return self.loc + self.scale * noise
        return sample_truncated_normal(
            tuple(shape),
            self.loc,
            self.scale,
            self.low,
            self.high,
            generator=generator,
            mode=truncation,
            dtype=self.loc.dtype,
        )


class LaplacePrior(_LocationScalePrior):
    """``Laplace(loc, scale)`` per coordinate (``−|x − μ|/b − log 2b``), optionally truncated.

    The gradient at ``x = μ`` is taken as 0 (docs/math.md, Laplace).

    Args:
        loc (float | Tensor): Location μ.
        scale (float | Tensor): Scale b (> 0).
        low (float | Tensor | None): Optional lower bound.
        high (float | Tensor | None): Optional upper bound.
    """

    def __init__(self, loc=0.0, scale=1.0, low=None, high=None) -> None:
        super().__init__(loc, scale, low, high)

    def log_density(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``−|θ − μ|/b − log 2b`` (subgradient 0 at ``θ = μ``)."""
        # torch's abs has subgradient 0 at 0 (docs/math.md, Laplace)
        return self.log_kernel(theta) - torch.log(2 * self.scale)

    def log_kernel(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``−|θ − μ|/b``."""
        return -(theta - self.loc).abs() / self.scale

    def log_density_gradient(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``−sign(θ − μ)/b``: 0 at ``θ = μ``, the subgradient torch's ``abs`` takes."""
        return -torch.sign(theta - self.loc) / self.scale

    def log_density_curvature(self, theta: Tensor) -> Tensor:
        """Zeros like ``theta`` (the kink at μ has no curvature to state)."""
        return torch.zeros_like(theta)

    def coordinate_log_normalizer(self) -> Tensor:
        """Per-coordinate ``log P(low ≤ x ≤ high)`` for ``x ~ Laplace(loc, scale)``."""
        laplace = torch.distributions.Laplace(self.loc, self.scale)
        return torch.log(laplace.cdf(self.high) - laplace.cdf(self.low))

    def sample(self, shape=None, generator=None, *, truncation: str = "reject", max_rounds: int = 1000) -> Tensor:
        """Draw θ of ``shape`` by inverse CDF, truncated to the box when there is one.

        Args:
            shape (Sequence[int] | None): The shape; ``None``: [`batch_shape`][torch_mapirl.priors.Prior.batch_shape].
            generator (torch.Generator | None): Source of randomness.
            truncation: ``"reject"`` (redraw outside the box) or ``"clip"``.
            max_rounds: Rejection rounds before giving up.
        """
        shape, generator = self._draw_arguments(shape, generator, truncation)

        def draw() -> Tensor:
            return self.loc + self.scale * _standard_laplace(shape, generator, self.loc)

        if self.low is None:
            return draw()
        return truncate(draw, self.low, self.high, mode=truncation, max_rounds=max_rounds)


def _standard_laplace(shape, generator, like: Tensor) -> Tensor:
    """Laplace(0, 1) by inverse CDF from one uniform draw per coordinate."""
    u = torch.rand(shape, generator=generator, dtype=like.dtype, device=like.device) - 0.5
    return -torch.sign(u) * torch.log1p(-2 * u.abs())
