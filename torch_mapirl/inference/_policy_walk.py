r"""PolicyWalk (Ramachandran & Amir 2007; docs/math.md, PolicyWalk) as a kernel: MH on a reward lattice.

The chain lives on the lattice ``w ∈ (δℤ)^d ∩ [low, high]^d`` (offset to the box's lower corner).
Each step proposes one coordinate moved by ``±δ``; a proposal outside the box is rejected (the
chain stays, which keeps the target restricted to the lattice invariant). The target is the
posterior ``P(w | X) ∝ P(X | R_w) P(w)``; acceptance is computed in log space. All of a chain's
proposal randomness (coordinate, direction, acceptance uniform) is drawn up front from its
generator, after its start, so a chain is fixed by its seed and its length.

The solve skipping of PolicyWalk is the region cache of [`OptimalQ`][torch_mapirl.OptimalQ]:
the likelihood first evaluates ``Q^π(w̃)`` with the current policy's cached factorization (the
region test); only when π is no longer optimal does it run policy iteration.
[`baselines.PolicyWalk`][torch_mapirl.baselines.PolicyWalk] is the paper's BIRL baseline on this
kernel's stepper (one chain, with its whole trace and timings).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl.errors import ArgumentError
from torch_mapirl.inference._kernels import ChainStatistics, ChainStepper, Kernel

__all__ = ["PolicyWalk", "PolicyWalkStepper", "lattice_of", "check_step_size"]


def lattice_of(
    prior, dimension: int, dtype: torch.dtype, step_size: float | None
) -> tuple[Tensor, Tensor, float, Tensor]:
    """The prior's box as a lattice: ``(low, high, δ, levels)`` with ``w_i = low_i + k_i δ``, ``k_i ≤ levels_i``.

    Args:
        prior: A prior with a box.
        dimension: ``d``.
        dtype: θ's dtype.
        step_size: δ; ``None``: ``0.05·(high − low)/2`` over the narrowest coordinate.

    Raises:
        ArgumentError: The prior has no box, or δ is not a finite number > 0.
    """
    if prior is None or prior.bounds is None:
        raise ArgumentError("PolicyWalk needs a prior with a box (low, high) to define its grid")
    low, high = (b.to(dtype).expand(dimension).clone() for b in prior.bounds)
    if step_size is None:
        step_size = 0.05 * float((high - low).min()) / 2
    check_step_size(step_size)
    levels = torch.floor((high - low) / float(step_size) + 1e-9).to(torch.int64)
    return low, high, float(step_size), levels


def check_step_size(step_size) -> None:
    """Refuse a lattice spacing that is not a finite number > 0."""
    if isinstance(step_size, bool) or not (
        isinstance(step_size, (int, float)) and math.isfinite(step_size) and step_size > 0
    ):
        raise ArgumentError(f"step_size must be a finite number > 0; got {step_size!r}")


@dataclass(frozen=True)
class PolicyWalk(Kernel):
    """PolicyWalk's lattice walk as a [`sample_posterior`][torch_mapirl.sample_posterior] kernel.

    Gradient-free and with no mode search: each chain starts at a uniform lattice point.

    Args:
        step_size: Lattice spacing δ; ``None``: ``0.05·(high − low)/2`` (docs/math.md, PolicyWalk).
        thinning: Iterations per kept draw after warm-up (burn-in).

    Raises:
        ArgumentError: At `check`, a prior without a box; a δ that is not a finite number > 0.
    """

    name: ClassVar[str] = "policy_walk"
    needs_gradient: ClassVar[bool] = False
    step_size: float | None = None
    thinning: int = 1

    def __post_init__(self) -> None:
        check_int(self.thinning, "thinning")
        if self.step_size is not None:
            check_step_size(self.step_size)

    @property
    def needs_mode(self) -> bool:
        """No: chains start on the lattice."""
        return False

    @property
    def needs_whitening(self) -> bool:
        """No: the walk is on θ's lattice."""
        return False

    def check(self, posterior, dimension: int) -> PolicyWalk:
        """The prior must have a box (the lattice's)."""
        self.lattice(posterior.prior, dimension, torch.float64)
        return self

    def lattice(self, prior, dimension: int, dtype: torch.dtype) -> tuple[Tensor, Tensor, float, Tensor]:
        """The prior's box as this kernel's lattice: ``(low, high, δ, levels)`` (see `lattice_of`)."""
        return lattice_of(prior, dimension, dtype, self.step_size)

    def setup(self, potential, seed: int, warmup_steps: int, iterations: int) -> PolicyWalkStepper:
        """A chain from a uniform lattice point drawn from its seed."""
        space = potential.space
        low, _, step, levels = self.lattice(potential.prior, space.dimension, space.dtype)
        generator = torch.Generator().manual_seed(seed)
        return PolicyWalkStepper(potential.log_posterior_value, low, step, levels, generator, iterations)


class PolicyWalkStepper(ChainStepper):
    """One PolicyWalk chain: a lattice point ``k`` and the log posterior there.

    Args:
        log_density: ``w ↦ log P(w | X)`` up to a constant (``−∞`` outside the support).
        low: ``(d,)`` the box's lower corner.
        step_size: δ.
        levels: ``(d,)`` the largest lattice index per coordinate.
        generator: The chain's only source of randomness.
        iterations: Steps the chain will take (its proposal randomness is drawn now).
        start: ``(d,)`` lattice indices to start from; a uniform lattice point when ``None``.
    """

    def __init__(
        self,
        log_density: Callable[[Tensor], float],
        low: Tensor,
        step_size: float,
        levels: Tensor,
        generator: torch.Generator,
        iterations: int,
        start: Tensor | None = None,
    ) -> None:
        self.log_density, self.low, self.step_size, self.levels = log_density, low, step_size, levels
        if start is None:
            u = torch.rand(low.numel(), generator=generator, dtype=torch.float64)
            start = torch.floor(u * (levels + 1).to(torch.float64)).to(torch.int64).clamp_max(levels)
        self.lattice = start
        self.current = log_density(self.weight_of(start))
        # all proposal randomness up front: coordinate, direction and the acceptance uniform
        self.coordinates = torch.randint(0, low.numel(), (iterations,), generator=generator)
        self.directions = torch.randint(0, 2, (iterations,), generator=generator) * 2 - 1
        self.uniforms = torch.rand(iterations, generator=generator, dtype=torch.float64)
        self.steps = self.accepted = self.evaluations = 0

    def weight_of(self, lattice: Tensor) -> Tensor:
        """The weight of lattice indices ``k``: ``low + k δ``."""
        return self.low + lattice.to(self.low.dtype) * self.step_size

    def step(self) -> None:
        """One proposal: a coordinate moved by ``±δ``, accepted by Metropolis–Hastings."""
        t = self.steps
        i, move = int(self.coordinates[t]), int(self.directions[t])
        level = int(self.lattice[i]) + move
        if 0 <= level <= int(self.levels[i]):
            proposal = self.lattice.clone()
            proposal[i] = level
            candidate = self.log_density(self.weight_of(proposal))
            self.evaluations += 1
            if candidate > -math.inf and math.log(max(float(self.uniforms[t]), 1e-300)) < candidate - self.current:
                self.lattice, self.current = proposal, candidate
                self.accepted += 1
        self.steps += 1

    def state(self) -> Tensor:
        """The current weight."""
        return self.weight_of(self.lattice)

    def to_theta(self, states: Tensor) -> Tensor:
        """The states are weights already."""
        return states

    def statistics(self) -> ChainStatistics:
        """Acceptance rate over every step (burn-in included, as the paper reports it)."""
        return ChainStatistics(
            acceptance=self.accepted / max(self.steps, 1),
            divergences=0,
            step_size=self.step_size,
            evaluations=self.evaluations / max(self.steps, 1),
        )
