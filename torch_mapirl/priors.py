r"""Priors over reward parameters, as ``nn.Module``s returning 0-dim log densities (Eq. 3; docs/math.md, Priors).

Each prior is i.i.d. over the coordinates of the parameter θ (the reward weights ``w`` in every
experiment of the paper; docs/math.md, Priors), optionally truncated to a box ``[low, high]`` — the
paper's ``|R| ≤ Rmax``. The box is part of the prior: outside it the log density is ``−∞`` and
[`fit_map`][torch_mapirl.fit_map] projects onto it after every step. Truncation changes only the
normalizer, so gradients inside the box are those of the untruncated density.

Hyperparameters are buffers (they move with ``.to()``) and are validated like
``torch.distributions`` arguments: ``scale`` is a standard deviation and must be positive,
``low < high`` everywhere, and everything must be finite.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from torch_mapirl.arguments import as_tensor
from torch_mapirl.errors import ArgumentError
from torch_mapirl.truncated import TRUNCATION_MODES, sample_truncated_normal, truncate

__all__ = ["Prior", "UniformPrior", "GaussianPrior", "LaplacePrior"]


def _buffer(value, name: str) -> Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float64).clone()
    bad = (~torch.isfinite(tensor)).nonzero()
    if bad.shape[0]:
        index = tuple(int(i) for i in bad[0])
        where = f"{name}{list(index)}" if tensor.dim() else name
        raise ArgumentError(f"{where} = {tensor[index].item()} is not finite")
    return tensor


def _check_positive(tensor: Tensor, name: str) -> None:
    bad = (tensor <= 0).nonzero()
    if bad.shape[0]:
        index = tuple(int(i) for i in bad[0])
        where = f"{name}{list(index)}" if tensor.dim() else name
        raise ArgumentError(f"{where} = {tensor[index].item()} must be > 0 (it is a standard deviation)")


class Prior(nn.Module):
    """Base class: an i.i.d. log density over θ, optionally truncated to ``[low, high]``.

    Args:
        low (float | Tensor | None): Lower bound of the box (scalar or per-coordinate), or ``None``.
        high (float | Tensor | None): Upper bound, or ``None``. Both or neither must be given.
    """

    def __init__(self, low=None, high=None) -> None:
        super().__init__()
        if (low is None) != (high is None):
            raise ArgumentError("give both low and high for a box, or neither")
        if low is None:
            self.register_buffer("low", None)
            self.register_buffer("high", None)
            return
        low, high = _buffer(low, "low"), _buffer(high, "high")
        try:
            gap = high - low
        except RuntimeError as error:
            raise ArgumentError(f"low {tuple(low.shape)} and high {tuple(high.shape)} do not broadcast") from error
        bad = (gap <= 0).nonzero()
        if bad.shape[0]:
            index = tuple(int(i) for i in bad[0])
            where = f"[{', '.join(map(str, index))}]" if gap.dim() else ""
            raise ArgumentError(
                f"low{where} = {low.expand_as(gap)[index].item()} must be < high{where} = "
                f"{high.expand_as(gap)[index].item()}"
            )
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    @property
    def bounds(self) -> tuple[Tensor, Tensor] | None:
        """``(low, high)`` for projection, or ``None`` when unbounded."""
        return None if self.low is None else (self.low, self.high)

    def forward(self, theta: Tensor, *, enforce_support: bool = True) -> Tensor:
        """The log density of ``theta`` (summed over coordinates): a 0-dim tensor.

        Args:
            theta: The parameter vector.
            enforce_support: Return ``−∞`` when a coordinate lies outside the box (the true
                truncated density). With ``False`` the smooth density with the same normalizer
                is returned everywhere: the objective of projected optimization (docs/math.md, Projection),
                where the box is enforced by projection rather than by ``−∞``.
        """
        theta = as_tensor(theta)
        self._check_shape(theta)
        log_density = self.log_density(theta).sum()
        if self.low is None:
            return log_density
        log_density = log_density - self._cached_normalizer(theta)
        if enforce_support and not bool(self.contains(theta)):
            return log_density + theta.new_tensor(-math.inf)
        return log_density

    def _cached_normalizer(self, theta: Tensor) -> Tensor:
        """[`log_normalizer`][], computed once per shape, dtype and device (it is a constant)."""
        key = (tuple(theta.shape), theta.dtype, theta.device) + tuple(
            (b.data_ptr(), b._version) for b in self.buffers()
        )
        if getattr(self, "_normalizer_key", None) != key:
            self._normalizer_key = key
            with torch.no_grad():
                self._normalizer_value = self.log_normalizer(theta.detach())
        return self._normalizer_value

    def contains(self, theta: Tensor) -> Tensor:
        """Whether every coordinate of ``theta`` lies in the box (always true without one)."""
        if self.low is None:
            return torch.tensor(True)
        return ((theta >= self.low) & (theta <= self.high)).all()

    def _check_shape(self, theta: Tensor) -> None:
        for name in ("low", "high", "loc", "scale"):
            value = getattr(self, name, None)
            if value is None or value.dim() == 0:
                continue
            try:
                torch.broadcast_shapes(value.shape, theta.shape)
            except RuntimeError as error:
                raise ArgumentError(
                    f"theta of shape {tuple(theta.shape)} does not match prior {name} of shape {tuple(value.shape)}"
                ) from error

    def log_density(self, theta: Tensor) -> Tensor:
        """Per-coordinate untruncated log density."""
        raise NotImplementedError

    def log_normalizer(self, theta: Tensor) -> Tensor:
        """``Σ log P(low ≤ x ≤ high)`` under the untruncated density (a constant)."""
        raise NotImplementedError

    def sample(self, shape, generator: torch.Generator | None = None, *, truncation: str = "reject") -> Tensor:
        """Draw θ of ``shape`` (truncated to the box: rejection by default, or ``"clip"``)."""
        raise NotImplementedError

    def _check_truncation(self, truncation: str) -> None:
        if truncation not in TRUNCATION_MODES:
            raise ArgumentError(f"truncation must be one of {TRUNCATION_MODES}; got {truncation!r}")


class UniformPrior(Prior):
    """Uniform on the box ``[low, high]``: log density ``−Σ log(high − low)`` inside, ``−∞`` outside.

    Args:
        low (float | Tensor): Lower bound (scalar or per-coordinate).
        high (float | Tensor): Upper bound.
    """

    def __init__(self, low, high) -> None:
        super().__init__(low, high)

    def log_density(self, theta: Tensor) -> Tensor:
        """Zeros like ``theta``: the density is constant on the box."""
        return torch.zeros_like(theta)

    def log_normalizer(self, theta: Tensor) -> Tensor:
        """``Σ log(high − low)`` over the coordinates of ``theta`` (a 0-dim constant)."""
        return torch.log(self.high - self.low).expand_as(theta).sum().to(theta.dtype)

    def sample(self, shape, generator=None, *, truncation: str = "reject") -> Tensor:
        """Draw θ of ``shape`` uniformly on the box (no truncation is needed).

        Args:
            shape (Sequence[int]): Sample shape.
            generator (torch.Generator | None): Source of randomness.
            truncation: Validated only: ``"reject"`` or ``"clip"``.
        """
        self._check_truncation(truncation)
        u = torch.rand(shape, generator=generator, dtype=self.low.dtype, device=self.low.device)
        return self.low + (self.high - self.low) * u

    def extra_repr(self) -> str:
        """The box."""
        return f"low={self.low.tolist()}, high={self.high.tolist()}"


class _LocationScalePrior(Prior):
    """Shared construction of the location-scale priors."""

    def __init__(self, loc, scale, low, high) -> None:
        super().__init__(low, high)
        self.register_buffer("loc", _buffer(loc, "loc"))
        scale = _buffer(scale, "scale")
        _check_positive(scale, "scale")
        self.register_buffer("scale", scale)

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
        z = (theta - self.loc) / self.scale
        return -0.5 * z * z - torch.log(self.scale) - 0.5 * math.log(2 * math.pi)

    def log_normalizer(self, theta: Tensor) -> Tensor:
        """``Σ log P(low ≤ x ≤ high)`` for ``x ~ N(loc, scale²)`` (a 0-dim constant)."""
        normal = torch.distributions.Normal(self.loc, self.scale)
        mass = normal.cdf(self.high) - normal.cdf(self.low)
        return torch.log(mass).expand_as(theta).sum().to(theta.dtype)

    def sample(self, shape, generator=None, *, truncation: str = "reject") -> Tensor:
        """Draw θ of ``shape``, truncated to the box when there is one.

        Args:
            shape (Sequence[int]): Sample shape.
            generator (torch.Generator | None): Source of randomness.
            truncation: ``"reject"`` (redraw outside the box) or ``"clip"``.
        """
        self._check_truncation(truncation)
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
        return -(theta - self.loc).abs() / self.scale - torch.log(2 * self.scale)

    def log_normalizer(self, theta: Tensor) -> Tensor:
        """``Σ log P(low ≤ x ≤ high)`` for ``x ~ Laplace(loc, scale)`` (a 0-dim constant)."""
        laplace = torch.distributions.Laplace(self.loc, self.scale)
        mass = laplace.cdf(self.high) - laplace.cdf(self.low)
        return torch.log(mass).expand_as(theta).sum().to(theta.dtype)

    def sample(self, shape, generator=None, *, truncation: str = "reject", max_rounds: int = 1000) -> Tensor:
        """Draw θ of ``shape`` by inverse CDF, truncated to the box when there is one.

        Args:
            shape (Sequence[int]): Sample shape.
            generator (torch.Generator | None): Source of randomness.
            truncation: ``"reject"`` (redraw outside the box) or ``"clip"``.
            max_rounds: Rejection rounds before giving up.
        """
        self._check_truncation(truncation)

        def draw() -> Tensor:
            return self.loc + self.scale * _standard_laplace(shape, generator, self.loc)

        if self.low is None:
            return draw()
        return truncate(draw, self.low, self.high, mode=truncation, max_rounds=max_rounds)


def _standard_laplace(shape, generator, like: Tensor) -> Tensor:
    """Laplace(0, 1) by inverse CDF from one uniform draw per coordinate."""
    u = torch.rand(shape, generator=generator, dtype=like.dtype, device=like.device) - 0.5
    return -torch.sign(u) * torch.log1p(-2 * u.abs())
