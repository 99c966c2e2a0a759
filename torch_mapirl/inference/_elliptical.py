r"""Elliptical slice sampling (Murray, Adams & MacKay 2010): a sampler with no step size to collapse.

Why it is here: at a sharp likelihood (β ≥ 10, γ = 0.99) the posterior's curvature changes by
10⁵–10⁹ between its flat interior and the walls where an expert's action stops winning
(docs/results.md, "Why NUTS's step size collapses"). NUTS adapts one step size, which the
stiffest wall sets, and then needs 10⁴ leapfrog steps to cross the flat directions.

Elliptical slice sampling has no step. Write the target as ``N(θ; m, diag(s²)) · L(θ)`` with a
Gaussian *reference* (the prior itself when it is an unbounded Gaussian, so ``L`` is the
likelihood; a Gaussian of a boxed prior's moments, with ``L = 0`` off the box). Each iteration:

1. Draw ``ν ~ N(0, diag(s²))`` and a slice level ``log y = log L(θ) + log U``.
2. Propose ``θ' = m + (θ − m) cos φ + ν sin φ`` on the ellipse through ``θ`` and ``m + ν``.
3. Accept the first ``θ'`` with ``log L(θ') > log y``. After each miss, shrink the angle's
   bracket toward 0, where ``θ' = θ`` always accepts.

Every iteration moves, it needs no gradient and nothing is tuned. Its cost is the number of
misses, which grows as the posterior narrows against the reference; `sampler_problems` says so
when it is high. The walls of a sharp likelihood only shrink a bracket, once per iteration, where
they force NUTS's step down for the whole run.

**Blocks.** An iteration may instead sweep the coordinates in blocks, one ellipse per block with
the other coordinates held (each is an elliptical slice update of the block's conditional, exact
because the reference is diagonal). Why: a point on a full ellipse moves every coordinate, so it
must clear every wall of the likelihood at once, and the chance that it does falls off
geometrically with the number of walls; an ellipse in a block meets only the walls its
coordinates touch. On the toy-text posteriors (docs/results.md) about √d random blocks per
iteration gave the worst coordinate 3–26× the effective draws per log-density evaluation of
the full ellipse on FrozenLake and Taxi, and about the same on CliffWalking (3× on its median
coordinate).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int, integer_like
from torch_mapirl.errors import ArgumentError
from torch_mapirl.inference._chains import run_steps
from torch_mapirl.inference._kernels import ChainStatistics, ChainStepper, Kernel
from torch_mapirl.priors import GaussianPrior

__all__ = [
    "ReferenceGaussian",
    "reference_gaussian",
    "check_elliptical_prior",
    "elliptical_chain",
    "EllipticalSlice",
    "EllipticalStepper",
    "check_blocks",
    "default_blocks",
]

# prior draws that moment-match the reference of a prior that is not an unbounded Gaussian
_MOMENT_DRAWS = 4096
# an angle bracket this narrow has shrunk onto the current state (reached only by rounding)
_SMALLEST_BRACKET = 1e-12


@dataclass(frozen=True)
class ReferenceGaussian:
    """The Gaussian ``N(mean, diag(std²))`` in θ-space that the ellipses are drawn from.

    Attributes:
        mean: ``(d,)``.
        std: ``(d,)`` positive standard deviations.
    """

    mean: Tensor
    std: Tensor

    def log_density(self, theta: Tensor) -> float:
        """``log N(θ; mean, diag(std²))`` up to its constant (which the slice test cancels)."""
        return -0.5 * float((((theta - self.mean) / self.std) ** 2).sum())

    def draw(self, generator: torch.Generator, block: Tensor | None = None) -> Tensor:
        """``ν ~ N(0, diag(std²))``, over the coordinates in ``block`` only when it is given."""
        std = self.std if block is None else self.std[block]
        return std * torch.randn(std.shape, generator=generator, dtype=std.dtype)


def reference_gaussian(prior, dimension: int, dtype: torch.dtype, generator: torch.Generator) -> ReferenceGaussian:
    """The reference for ``prior`` in θ-space: the prior itself where it is an unbounded Gaussian.

    An unbounded `GaussianPrior` is its own reference, so the slice test reads the likelihood
    alone. A prior with a box (uniform, or a truncated Gaussian or Laplace) gets the Gaussian
    with the mean and standard deviation of ``_MOMENT_DRAWS`` of its draws: on the box the ratio
    of prior to reference is bounded, and outside it the log density is ``−∞``, which the slice
    test rejects.

    Args:
        prior: The posterior's prior.
        dimension: ``d``.
        dtype: θ's dtype.
        generator: Source of the moment-matching draws.

    Returns:
        The `ReferenceGaussian`.

    Raises:
        ArgumentError: The prior is neither an unbounded Gaussian nor boxed. With tails heavier
            than a Gaussian's (an unbounded Laplace prior) the ratio of target to reference grows
            without bound, and the slice test rejects every move back from the tails.
    """
    if _is_unbounded_gaussian(prior):
        return ReferenceGaussian(
            prior.loc.to(dtype).expand(dimension).clone(), prior.scale.to(dtype).expand(dimension).clone()
        )
    check_elliptical_prior(prior)
    draws = prior.sample((_MOMENT_DRAWS, dimension), generator=generator).to(dtype)
    return ReferenceGaussian(draws.mean(0), draws.std(0).clamp_min(torch.finfo(dtype).tiny))


def _is_unbounded_gaussian(prior) -> bool:
    return type(prior) is GaussianPrior and prior.bounds is None


def check_elliptical_prior(prior) -> None:
    """Refuse a prior the elliptical slice sampler cannot take (see `reference_gaussian`).

    Raises:
        ArgumentError: Neither an unbounded `GaussianPrior` nor a prior with a box.
    """
    if not _is_unbounded_gaussian(prior) and (prior is None or prior.bounds is None):
        raise ArgumentError(
            "EllipticalSlice needs a GaussianPrior without bounds or a prior with a box (low/high); "
            f"got {type(prior).__name__} without one, whose tails are heavier than the Gaussian its ellipses "
            "come from. Give the prior a box, or sample with kernel=NUTS()"
        )


@dataclass(frozen=True)
class EllipticalSlice(Kernel):
    """Elliptical slice sampling (Murray, Adams & MacKay 2010): no gradient and no step size.

    Use it where NUTS's step size collapses (a sharp likelihood, β ≥ 10 at γ = 0.99): each
    iteration costs a few likelihood solves and always moves. Its ellipses are drawn from the
    prior (an unbounded Gaussian prior exactly, a boxed prior through a Gaussian of its
    moments), so it suits posteriors no narrower than the prior by orders of magnitude; warm-up
    is burn-in only.

    Args:
        blocks (int | Sequence[Sequence[int]] | None): Each iteration sweeps the coordinates in
            this many blocks of a fresh random partition, one ellipse per block with the rest
            held; or in the blocks of a fixed partition given as coordinate lists (e.g. the
            features of one region each). ``None`` (default): ``round(√d)`` random blocks,
            which on the toy-text posteriors gave the worst coordinate 3–26× the effective
            draws per evaluation of one ellipse through all ``d`` (``1``), whose moves must
            clear every wall of a sharp likelihood at once.
        thinning: Iterations per kept draw after warm-up.
        start: Where chains start: ``"laplace"`` (default), a draw of the whitened Laplace
            approximation in the unconstrained space, which costs the mode search and a full
            Hessian before the chains; ``"prior"``, a draw of the prior, which costs nothing
            and is over-dispersed (as R-hat wants), but needs a longer burn-in where the
            posterior is much narrower than the prior.

    Raises:
        ArgumentError: A setting breaks its rule; at `check`, a prior that is neither an
            unbounded Gaussian nor boxed.
    """

    name: ClassVar[str] = "elliptical"
    needs_gradient: ClassVar[bool] = False
    blocks: Any = None
    thinning: int = 1
    start: str = "laplace"

    def __post_init__(self) -> None:
        check_int(self.thinning, "thinning")
        if self.start not in _STARTS:
            raise ArgumentError(f"start must be one of {_STARTS}; got {self.start!r}")

    @property
    def needs_mode(self) -> bool:
        """Only to start from the Laplace approximation."""
        return self.start == "laplace"

    @property
    def needs_whitening(self) -> bool:
        """Only to start from the Laplace approximation."""
        return self.start == "laplace"

    def check(self, posterior, dimension: int) -> EllipticalSlice:
        """The prior checked, and ``blocks`` resolved to a count or a partition."""
        check_elliptical_prior(posterior.prior)
        return replace(self, blocks=check_blocks(self.blocks, dimension))

    def setup(self, potential, seed: int, warmup_steps: int, iterations: int) -> EllipticalStepper:
        """A chain from its own generator: its start, then its reference, then its slices."""
        generator = torch.Generator().manual_seed(seed)
        space = potential.space
        if self.start == "laplace":
            z = torch.randn(space.dimension, generator=generator, dtype=space.dtype)
            with torch.no_grad():
                start = potential.theta_of_u(potential.u_of_z(z))
        else:
            start = potential.prior.sample((space.dimension,), generator=generator).to(space.dtype)
        reference = reference_gaussian(potential.prior, space.dimension, space.dtype, generator)
        # in θ-space: a box is a wall the slice test meets, not a bijection
        return EllipticalStepper(potential.log_posterior_value, reference, start, generator, self.blocks)


_STARTS = ("laplace", "prior")


class EllipticalStepper(ChainStepper):
    """One elliptical slice chain on ``log_density`` from ``start``.

    Args:
        log_density: ``θ ↦ log p(θ)`` (a float, up to a constant; ``−∞`` outside the support).
        reference: The Gaussian the ellipses are drawn from.
        start: ``(d,)`` the first state.
        generator: The chain's only source of randomness.
        blocks: An int ``k``: each iteration updates the coordinates in ``k`` blocks of a fresh
            random partition (``1``: one ellipse through all of them); or a fixed partition,
            a list of coordinate lists (as `check_blocks` returns it).
    """

    def __init__(
        self,
        log_density: Callable[[Tensor], float],
        reference: ReferenceGaussian,
        start: Tensor,
        generator: torch.Generator,
        blocks: int | list[list[int]] = 1,
    ) -> None:
        self.log_density, self.reference, self.generator = log_density, reference, generator
        self.u = start.clone()
        self.log_ratio = log_density(self.u) - reference.log_density(self.u)
        self.evaluations, self.iterations = 1, 0
        self.blocks = blocks
        self.fixed = None if isinstance(blocks, int) else [torch.as_tensor(b, dtype=torch.long) for b in blocks]

    def step(self) -> None:
        """One sweep: a slice update per block."""
        for block in self.fixed or _random_partition(self.u.numel(), self.blocks, self.generator):
            self.u, self.log_ratio, used = _slice_step(
                self.log_density, self.reference, self.u, self.log_ratio, self.generator, block
            )
            self.evaluations += used
        self.iterations += 1

    def state(self) -> Tensor:
        """θ."""
        return self.u

    def to_theta(self, states: Tensor) -> Tensor:
        """The states are θ already."""
        return states

    def statistics(self) -> ChainStatistics:
        """Every iteration moves (acceptance 1); evaluations per iteration; blocks per sweep."""
        count = len(self.fixed) if self.fixed is not None else self.blocks
        return ChainStatistics(
            acceptance=1.0,
            divergences=0,
            step_size=math.nan,
            evaluations=self.evaluations / max(self.iterations, 1),
            blocks=count,
        )


def elliptical_chain(
    log_density: Callable[[Tensor], float],
    reference: ReferenceGaussian,
    start: Tensor,
    *,
    warmup_steps: int,
    num_samples: int,
    thinning: int,
    generator: torch.Generator,
    blocks: int | list[list[int]] = 1,
) -> tuple[Tensor, ChainStatistics]:
    """One elliptical slice chain on any ``log_density``, by the runner's loop.

    Returns:
        ``(num_samples, d)`` draws and the chain's `ChainStatistics`.
    """
    stepper = EllipticalStepper(log_density, reference, start, generator, blocks)
    draws = run_steps(stepper, warmup_steps, num_samples, thinning)
    return draws, stepper.statistics()


def _random_partition(dimension: int, blocks: int, generator: torch.Generator) -> list[Tensor | None]:
    """``blocks`` near-equal random blocks of the coordinates (one block: ``[None]``, all of them)."""
    if blocks == 1:  # the full ellipse draws nothing for a partition (its chains predate blocks)
        return [None]
    return list(torch.randperm(dimension, generator=generator).tensor_split(blocks))


def _slice_step(
    log_density, reference: ReferenceGaussian, u: Tensor, log_ratio: float, generator, block: Tensor | None = None
):
    """One elliptical slice update of ``block`` (all coordinates when ``None``), the rest held.

    Returns:
        The new state, its log ratio to the reference, and the evaluations it took.
    """
    nu = reference.draw(generator, block)
    level = log_ratio + math.log(_uniform(generator))
    angle = 2.0 * math.pi * _uniform(generator)
    low, high = angle - 2.0 * math.pi, angle
    mean = reference.mean if block is None else reference.mean[block]
    offset = (u if block is None else u[block]) - mean
    used = 0
    while True:
        moved = mean + offset * math.cos(angle) + nu * math.sin(angle)
        proposal = moved if block is None else u.index_put((block,), moved)
        proposal_ratio = log_density(proposal) - reference.log_density(proposal)
        used += 1
        if proposal_ratio > level:
            return proposal, proposal_ratio, used
        if high - low < _SMALLEST_BRACKET:  # the limit of the shrinkage is the current state
            return u, log_ratio, used
        # shrink the bracket toward angle 0 (the current state), which always lies on the slice
        if angle < 0.0:
            low = angle
        else:
            high = angle
        angle = low + (high - low) * _uniform(generator)


def check_blocks(blocks, dimension: int) -> int | list[list[int]]:
    """The elliptical sampler's ``blocks`` argument, checked: a block count or a fixed partition.

    Args:
        blocks: ``None`` (about ``√d`` random blocks per iteration, the measured default), an int
            in ``[1, d]``, or a sequence of coordinate sequences that holds each of ``0 … d−1``
            exactly once.
        dimension: ``d``.

    Returns:
        The count, or the partition as lists of ints (plain data, for worker processes).

    Raises:
        ArgumentError: Naming the rule broken and the offending block or coordinate.
    """
    if blocks is None:
        return default_blocks(dimension)
    count = integer_like(blocks)
    if count is not None:
        if not 1 <= count <= dimension:
            raise ArgumentError(f"blocks must be between 1 and d = {dimension} (coordinates); got {count}")
        return count
    scalar = isinstance(blocks, Tensor) and blocks.dim() == 0  # a 0-dim float tensor has no partition
    if isinstance(blocks, (str, bytes)) or not hasattr(blocks, "__iter__") or scalar:
        raise ArgumentError(
            f"blocks must be None, an int or a partition of the {dimension} coordinates; got {type(blocks).__name__}"
        )
    partition = [_block_indices(block, i, dimension) for i, block in enumerate(blocks)]
    owner: dict[int, int] = {}
    for i, block in enumerate(partition):
        for coordinate in block:
            if owner.get(coordinate) == i:
                raise ArgumentError(f"coordinate {coordinate} appears twice in blocks[{i}]")
            if coordinate in owner:
                raise ArgumentError(f"coordinate {coordinate} is in blocks[{owner[coordinate]}] and in blocks[{i}]")
            owner[coordinate] = i
    missing = [c for c in range(dimension) if c not in owner]
    if missing:
        raise ArgumentError(
            f"blocks leave out coordinate(s) {missing[:10]}: each of the {dimension} must be in exactly one block"
        )
    return partition


def default_blocks(dimension: int) -> int:
    """``round(√d)``: the block count that did best or near it on the toy-text posteriors."""
    return max(1, round(math.sqrt(dimension)))


def _block_indices(block, index: int, dimension: int) -> list[int]:
    """One block of a fixed partition as ints in ``[0, d)``, or the error that names it."""
    values = torch.as_tensor(block).reshape(-1)
    if values.numel() == 0:
        raise ArgumentError(f"blocks[{index}] is empty; every block needs at least one coordinate")
    if values.dtype.is_floating_point or values.dtype == torch.bool:
        raise ArgumentError(f"blocks[{index}] must hold integer coordinates; got dtype {values.dtype}")
    outside = values[(values < 0) | (values >= dimension)]
    if outside.numel():
        raise ArgumentError(f"blocks[{index}] holds coordinate {int(outside[0])}, outside 0..{dimension - 1}")
    return [int(v) for v in values]


def _uniform(generator: torch.Generator) -> float:
    """A uniform draw in (0, 1) (never exactly 0: its log is taken)."""
    return float(torch.rand((), generator=generator, dtype=torch.float64).clamp_min(1e-300))
