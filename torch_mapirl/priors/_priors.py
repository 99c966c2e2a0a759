"""The priors (see the package docstring)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.distributions import Distribution, constraints

from torch_mapirl._arguments import as_generator, as_tensor, integer_like
from torch_mapirl.errors import ArgumentError
from torch_mapirl.priors._truncated import TRUNCATION_MODES

__all__ = ["Prior", "UniformPrior"]

_HYPERPARAMETERS = ("low", "high", "loc", "scale")


def _buffer(value, name: str) -> Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float64).clone()
    bad = (~torch.isfinite(tensor)).nonzero()
    if bad.shape[0]:
        index = tuple(int(i) for i in bad[0])
        where = f"{name}{list(index)}" if tensor.dim() else name
        raise ArgumentError(f"{where} = {tensor[index].item()} is not finite")
    return tensor


def _refuse_nan(theta: Tensor) -> None:
    """Refuse a NaN coordinate (not under ``torch.func``, whose wrapped tensors cannot be branched on)."""
    if isinstance(theta, Tensor) and not torch._C._functorch.is_functorch_wrapped_tensor(theta):
        bad = torch.isnan(theta.detach()).nonzero()
        if bad.shape[0]:
            index = list(int(i) for i in bad[0])
            where = f"theta{index}" if theta.dim() else "theta"
            raise ArgumentError(f"{where} is nan: a prior has no density there")


def _check_positive(tensor: Tensor, name: str) -> None:
    bad = (tensor <= 0).nonzero()
    if bad.shape[0]:
        index = tuple(int(i) for i in bad[0])
        where = f"{name}{list(index)}" if tensor.dim() else name
        raise ArgumentError(f"{where} = {tensor[index].item()} must be > 0 (it is a standard deviation)")


class Prior(nn.Module, Distribution):
    """Base class: an i.i.d. log density over θ, optionally truncated to ``[low, high]``.

    A ``torch.distributions.Distribution`` over one coordinate, batched over the hyperparameters'
    shape ([`batch_shape`][]; event shape ``()``), with the box as [`support`][]. ``prior(theta)`` is
    the joint log density of one θ (0-dim), ``prior(thetas, event_dim=1)`` that of each θ of a batch,
    [`log_prob`][] the per-coordinate one. ``validate_args`` is always ``False``: the constructor checks
    the hyperparameters more strictly than [`arg_constraints`][] (finite, ``low < high``, with an
    [`ArgumentError`][torch_mapirl.errors.ArgumentError]), and a value outside the box gets ``−∞``, not
    torch's ``ValueError``: the library evaluates points outside it (``enforce_support=False``).

    Args:
        low (float | Tensor | None): Lower bound of the box (scalar or per-coordinate), or ``None``.
        high (float | Tensor | None): Upper bound, or ``None``. Both or neither must be given.
    """

    def __init__(self, low=None, high=None) -> None:
        nn.Module.__init__(self)
        Distribution.__init__(self, validate_args=False)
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

    @property
    def batch_shape(self) -> torch.Size:
        """The broadcast shape of the hyperparameters: ``()`` when all are scalars, else ``(d,)`` or wider."""
        shapes = [tuple(getattr(self, n).shape) for n in _HYPERPARAMETERS if getattr(self, n, None) is not None]
        try:
            return torch.broadcast_shapes(*shapes)
        except RuntimeError as error:
            raise ArgumentError(f"the prior's hyperparameters of shapes {shapes} do not broadcast") from error

    @property
    def arg_constraints(self) -> dict[str, constraints.Constraint]:
        """``low`` and ``high`` real when there is a box (the constructor also demands finite, ``low < high``)."""
        return {} if self.low is None else {"low": constraints.real, "high": constraints.real}

    @constraints.dependent_property(is_discrete=False, event_dim=0)
    def support(self) -> constraints.Constraint:
        """``constraints.interval(low, high)`` with a box (closed, as [`contains`][]), else ``constraints.real``."""
        return constraints.real if self.low is None else constraints.interval(self.low, self.high)

    def forward(self, theta: Tensor, *, enforce_support: bool = True, event_dim: int | None = None) -> Tensor:
        """The log density of ``theta``, summed over the coordinates of each θ.

        Args:
            theta (Tensor): The parameter vector, or with ``event_dim`` a batch of them.
            enforce_support (bool): Return ``−∞`` when a coordinate lies outside the box (the true
                truncated density); with ``event_dim``, for each θ of the batch that has one. With
                ``False`` the smooth density with the same normalizer is returned everywhere: the
                objective of projected optimization (docs/math.md, Projection), where the box is
                enforced by projection rather than by ``−∞``.
            event_dim (int | None): ``None``: all of ``theta`` is one θ, and the result is 0-dim.
                ``k``: the last ``k`` dims of ``theta`` (broadcast against the hyperparameters) are
                one θ and the leading dims a batch: the result has shape ``theta.shape[:-k]``
                (``k = 0`` gives [`log_prob`][]).

        Raises:
            ArgumentError: ``theta`` does not broadcast with a hyperparameter, ``event_dim`` is
                not an int from 0 to its number of dims, or a coordinate of ``theta`` is NaN (no
                density is defined there; ``±∞`` is a point outside every box and gets ``−∞``).
        """
        theta = as_tensor(theta)
        if isinstance(theta, (list, tuple)):  # a plain list of numbers is a θ too
            theta = torch.tensor(theta, dtype=torch.float64)
        self._check_shape(theta)
        _refuse_nan(theta)
        if event_dim is not None:
            return self._batched(theta, event_dim, enforce_support)
        log_density = self.log_density(theta).sum()
        if self.low is None:
            return log_density
        log_density = log_density - self._cached_normalizer(theta)
        if enforce_support and not bool(self.contains(theta)):
            return log_density + theta.new_tensor(-math.inf)
        return log_density

    def log_prob(self, value: Tensor, *, enforce_support: bool = True) -> Tensor:
        """Per-coordinate log densities, each less its own log normalizer: ``self(value, event_dim=0)``.

        Args:
            value (Tensor): Any shape that broadcasts with [`batch_shape`][] (the result's shape).
            enforce_support (bool): ``−∞`` at the coordinates outside the box (else the smooth density).
        """
        return self.forward(value, enforce_support=enforce_support, event_dim=0)

    def _batched(self, theta: Tensor, event_dim: int, enforce_support: bool) -> Tensor:
        """[`forward`][] for a batch: sums over the last ``event_dim`` dims, ``−∞`` per θ."""
        shape = self._broadcast_shape(theta, event_dim)
        log_density = _sum_last(self.log_density(theta).expand(shape), event_dim)
        if self.low is None:
            return log_density
        log_density = log_density - self._cached_normalizer(theta, event_dim)
        if enforce_support:
            outside = ~_sum_last(self.support.check(theta).expand(shape), event_dim, all_=True)
            log_density = log_density + torch.zeros_like(log_density).masked_fill_(outside, -math.inf)
        return log_density

    def _broadcast_shape(self, theta: Tensor, event_dim: int) -> torch.Size:
        shape = torch.broadcast_shapes(theta.shape, self.batch_shape)
        if isinstance(event_dim, bool) or not isinstance(event_dim, int) or not 0 <= event_dim <= len(shape):
            raise ArgumentError(
                f"event_dim must be an int from 0 to {len(shape)} (the dims of theta); got {event_dim!r}"
            )
        return shape

    def _cached_normalizer(self, theta: Tensor, event_dim: int | None = None) -> Tensor:
        """[`log_normalizer`][], computed once per shape, dtype, device and event_dim (it is a constant)."""
        key = (tuple(theta.shape), theta.dtype, theta.device, event_dim) + tuple(
            (b.data_ptr(), b._version) for b in self.buffers()
        )
        if getattr(self, "_normalizer_key", None) != key:
            self._normalizer_key = key
            with torch.no_grad():
                if event_dim is None:
                    self._normalizer_value = self.log_normalizer(theta.detach())
                else:
                    normalizer = self.coordinate_log_normalizer().expand(self._broadcast_shape(theta, event_dim))
                    self._normalizer_value = _sum_last(normalizer, event_dim).to(theta.dtype)
        return self._normalizer_value

    def contains(self, theta: Tensor, *, event_dim: int | None = None) -> Tensor:
        """Whether every coordinate of ``theta`` (of each θ with ``event_dim``, as in [`forward`][]) is in the box."""
        if event_dim is None:
            return torch.tensor(True) if self.low is None else self.support.check(theta).all()
        shape = self._broadcast_shape(theta, event_dim)
        inside = theta.new_ones((), dtype=torch.bool) if self.low is None else self.support.check(theta)
        return _sum_last(inside.expand(shape), event_dim, all_=True)

    def _check_shape(self, theta: Tensor) -> None:
        for name in _HYPERPARAMETERS:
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
        """Per-coordinate untruncated log density (a subclass states it)."""
        raise NotImplementedError(f"{type(self).__name__} must implement log_density(theta)")

    def log_kernel(self, theta: Tensor) -> Tensor:
        """Per-coordinate θ-dependent part of [`log_density`][] (it less a constant): a closed form's per-call work."""
        return self.log_density(theta)

    def log_density_gradient(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``∂/∂θ`` of [`log_density`][] in closed form (the library's priors state it).

        A prior of the user's own need not: the evaluation then differentiates its ``forward``.
        """
        raise NotImplementedError(f"{type(self).__name__} states no log_density_gradient: autograd differentiates it")

    def log_density_curvature(self, theta: Tensor) -> Tensor:
        """Per-coordinate ``∂²/∂θ²`` of [`log_density`][] (the log density is a sum, so its Hessian is diagonal)."""
        raise NotImplementedError(f"{type(self).__name__} states no log_density_curvature: autograd differentiates it")

    def coordinate_log_normalizer(self) -> Tensor:
        """Per-coordinate ``log P(low ≤ x ≤ high)`` under the untruncated density, of [`batch_shape`][]."""
        raise NotImplementedError

    def log_normalizer(self, theta: Tensor) -> Tensor:
        """``Σ log P(low ≤ x ≤ high)`` over the coordinates of ``theta`` (a 0-dim constant)."""
        return self.coordinate_log_normalizer().expand_as(theta).sum().to(theta.dtype)

    def sample(self, shape=None, generator: torch.Generator | None = None, *, truncation: str = "reject") -> Tensor:
        """Draw θ of ``shape`` (truncated to the box: rejection by default, or ``"clip"``).

        ``shape`` is the whole shape of the draw, which the hyperparameters broadcast against (not
        torch's ``sample_shape`` prefix to [`batch_shape`][]); ``None`` draws one of [`batch_shape`][].
        """
        raise NotImplementedError

    def _draw_arguments(self, shape, generator, truncation: str) -> tuple[torch.Size, torch.Generator | None]:
        """``sample``'s arguments checked alike by every prior: the shape, the generator (or an int seed)."""
        if truncation not in TRUNCATION_MODES:
            raise ArgumentError(f"truncation must be one of {TRUNCATION_MODES}; got {truncation!r}")
        count = integer_like(shape)
        if shape is None:
            shape = self.batch_shape
        elif count is not None:
            shape = (count,)
        if isinstance(shape, (str, bytes)) or not all(integer_like(n) is not None and n >= 0 for n in shape):
            raise ArgumentError(f"shape must be None, an int or a sequence of ints >= 0; got {shape!r}")
        generator = None if generator is None else as_generator(generator)
        return torch.Size(int(n) for n in shape), generator

    # The rest of torch's Distribution interface: what a prior does not state says so.
    def _unstated(self, what: str):
        raise NotImplementedError(
            f"{type(self).__name__} does not implement {what}: a prior states its log density, its gradient and "
            "curvature, and a sampler (log_prob, sample); build the torch.distributions counterpart from its "
            "loc, scale, low and high for anything else"
        )

    @property
    def mean(self) -> Tensor:
        """The mean of each coordinate, where the prior states it."""
        return self._unstated("mean")

    @property
    def variance(self) -> Tensor:
        """The variance of each coordinate, where the prior states it."""
        return self._unstated("variance")

    def cdf(self, value: Tensor) -> Tensor:
        """Not stated (see [`mean`][])."""
        return self._unstated("cdf")

    def icdf(self, value: Tensor) -> Tensor:
        """Not stated (see [`mean`][])."""
        return self._unstated("icdf")

    def entropy(self) -> Tensor:
        """Not stated (see [`mean`][])."""
        return self._unstated("entropy")

    def rsample(self, sample_shape=torch.Size()) -> Tensor:  # noqa: B008 - torch's own signature
        """Not stated: the samplers here are not reparameterized (use [`sample`][])."""
        return self._unstated("rsample")

    def expand(self, batch_shape, _instance=None):
        """Not stated: build the prior with hyperparameters of the shape you need."""
        return self._unstated("expand")


def _sum_last(tensor: Tensor, count: int, *, all_: bool = False) -> Tensor:
    """Sum (or ``all``) over the last ``count`` dims; none when ``count`` is 0 (torch reduces all for ``dim=()``)."""
    if count == 0:
        return tensor
    dims = tuple(range(-count, 0))
    return tensor.all(dim=dims) if all_ else tensor.sum(dim=dims)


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

    def log_kernel(self, theta: Tensor) -> Tensor:
        """Zeros like ``theta``."""
        return torch.zeros_like(theta)

    def log_density_gradient(self, theta: Tensor) -> Tensor:
        """Zeros like ``theta``."""
        return torch.zeros_like(theta)

    def log_density_curvature(self, theta: Tensor) -> Tensor:
        """Zeros like ``theta``."""
        return torch.zeros_like(theta)

    def coordinate_log_normalizer(self) -> Tensor:
        """Per-coordinate ``log(high − low)``."""
        return torch.log(self.high - self.low)

    def sample(self, shape=None, generator=None, *, truncation: str = "reject") -> Tensor:
        """Draw θ of ``shape`` uniformly on the box (no truncation is needed).

        Args:
            shape (Sequence[int] | None): The shape; ``None``: [`batch_shape`][torch_mapirl.priors.Prior.batch_shape].
            generator (torch.Generator | None): Source of randomness.
            truncation: Validated only: ``"reject"`` or ``"clip"``.
        """
        shape, generator = self._draw_arguments(shape, generator, truncation)
        u = torch.rand(shape, generator=generator, dtype=self.low.dtype, device=self.low.device)
        return self.low + (self.high - self.low) * u

    @property
    def mean(self) -> Tensor:
        """``(low + high) / 2``."""
        return (self.low + self.high) / 2

    @property
    def variance(self) -> Tensor:
        """``(high − low)² / 12``."""
        return (self.high - self.low) ** 2 / 12

    def extra_repr(self) -> str:
        """The box."""
        return f"low={self.low.tolist()}, high={self.high.tolist()}"
