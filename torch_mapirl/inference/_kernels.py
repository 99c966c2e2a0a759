r"""Samplers as kernel objects: what each needs from the runner, and how one of its chains steps.

A kernel is a frozen record of a sampler's settings (Pyro's ``MCMCKernel`` split in two: the
record, which is plain data and crosses to worker processes, and the `ChainStepper` it sets up
for one chain). [`sample_posterior`][torch_mapirl.sample_posterior] reads what a kernel
declares — whether it needs the ``u``-space mode (``needs_mode``) and the Laplace whitening
there (``needs_whitening``, a full Hessian), whether it evaluates gradients
(``needs_gradient``) — and runs every kernel's chains through the
one loop of ``_chains.run_steps``. Each stepper returns its statistics as a `ChainStatistics`.

Here: `NUTS` and `HMC` (Pyro's kernels, stepped by our loop: the same draws as Pyro's ``MCMC``
for the same seed, tested). The gradient-free kernels are `EllipticalSlice` (``_elliptical``)
and `PolicyWalk` (``_policy_walk``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import torch
from torch import Tensor

from torch_mapirl._arguments import check_fraction, check_int
from torch_mapirl._optional import require
from torch_mapirl.errors import ArgumentError

if TYPE_CHECKING:
    from torch_mapirl._posterior import LogPosterior
    from torch_mapirl.inference._potential import WhitenedPotential

__all__ = ["Kernel", "ChainStepper", "ChainStatistics", "NUTS", "HMC", "check_kernel"]


@dataclass(frozen=True)
class ChainStatistics:
    """What one chain reports besides its draws.

    Attributes:
        acceptance: Mean acceptance probability (or rate) after warm-up.
        divergences: Divergent transitions after warm-up (0 for kernels without).
        step_size: The adapted step size (NaN for kernels without one).
        evaluations: Log-density evaluations per iteration (NaN where not counted).
        blocks: Slice updates per iteration (the elliptical kernel's blocks; 1 otherwise).
    """

    acceptance: float
    divergences: int
    step_size: float
    evaluations: float = math.nan
    blocks: int = 1


class ChainStepper(ABC):
    """One chain of a kernel, set up on a potential: the runner calls `step` once per iteration."""

    #: The step size a progress line or a callback reports (NaN for kernels without one).
    step_size: float = math.nan

    @abstractmethod
    def step(self) -> None:
        """Advance the chain by one iteration."""

    @abstractmethod
    def state(self) -> Tensor:
        """The current state, in the stepper's own coordinates (kept for each draw).

        The runner keeps the tensor itself, so a stepper must replace its state, never write into it.
        """

    @abstractmethod
    def to_theta(self, states: Tensor) -> Tensor:
        """``(n, d)`` kept states mapped to θ (one batched map, so draws do not depend on batching)."""

    @abstractmethod
    def statistics(self) -> ChainStatistics:
        """The chain's statistics after its last iteration."""


class Kernel(ABC):
    """A sampler's settings and what it needs; subclasses are frozen dataclasses.

    Attributes:
        name: Recorded as [`PosteriorSamples.kernel`][torch_mapirl.PosteriorSamples].
        needs_gradient: The kernel evaluates the log density's gradient.
        thinning: Iterations per kept draw after warm-up.
    """

    name: ClassVar[str]
    needs_gradient: ClassVar[bool]
    thinning: int

    @property
    def needs_mode(self) -> bool:
        """Whether the runner searches the ``u``-space mode first (chains start around it)."""
        return True

    @property
    def needs_whitening(self) -> bool:
        """Whether the runner whitens by the Laplace covariance at the mode (a full Hessian)."""
        return True

    def check(self, posterior: LogPosterior, dimension: int) -> Kernel:
        """Refuse a posterior the kernel cannot sample; returns the kernel with defaults resolved.

        Args:
            posterior: The [`LogPosterior`][torch_mapirl.LogPosterior].
            dimension: ``d``.
        """
        return self

    @abstractmethod
    def setup(self, potential: WhitenedPotential, seed: int, warmup_steps: int, iterations: int) -> ChainStepper:
        """One chain's stepper from its seed, started where the kernel starts its chains.

        Args:
            potential: The `WhitenedPotential`.
            seed: The chain's seed (torch's global generator is forked around the chain and
                seeded with it, for Pyro's kernels).
            warmup_steps: Warm-up iterations the chain will run first (for adaptation).
            iterations: All iterations the chain will run, warm-up included.
        """


def check_kernel(kernel) -> Kernel:
    """The ``kernel`` argument: a `Kernel`; ``None`` is ``NUTS()``; a name is refused with the fix."""
    if kernel is None:
        return NUTS()
    if isinstance(kernel, Kernel):
        return kernel
    if isinstance(kernel, str):
        names = {"nuts": "NUTS()", "hmc": "HMC()", "elliptical": "EllipticalSlice()", "policy_walk": "PolicyWalk()"}
        fix = names.get(kernel, "NUTS()")
        raise ArgumentError(
            f"kernel must be a kernel object such as torch_mapirl.inference.{fix}; got the string {kernel!r} "
            f"(its options are the kernel's own now: kernel={fix.replace('()', '(...)')})"
        )
    raise ArgumentError(
        f"kernel must be a Kernel (NUTS, HMC, EllipticalSlice, PolicyWalk) or None; got {type(kernel).__name__}"
    )


@dataclass(frozen=True)
class _Hamiltonian(Kernel):
    """What NUTS and HMC share: Pyro's kernel on the whitened ``z``, with step and mass adaptation."""

    needs_gradient: ClassVar[bool] = True
    _pyro_name: ClassVar[str]
    target_accept: float = 0.8
    adapt_mass_matrix: bool = True
    dense_mass: bool = False
    whiten: bool = True
    thinning: int = 1

    @property
    def needs_whitening(self) -> bool:
        """``whiten``."""
        return self.whiten

    def __post_init__(self) -> None:
        check_fraction(self.target_accept, "target_accept")
        check_int(self.thinning, "thinning")
        for name in ("adapt_mass_matrix", "dense_mass", "whiten"):
            if not isinstance(getattr(self, name), bool):
                raise ArgumentError(f"{name} must be a bool; got {getattr(self, name)!r}")

    def _own_options(self) -> dict:
        """The Pyro keyword of the subclass's own setting."""
        raise NotImplementedError

    def setup(self, potential, seed: int, warmup_steps: int, iterations: int) -> ChainStepper:
        """See `Kernel.setup`."""
        pyro_kernel = getattr(require("pyro.infer.mcmc", "mcmc", f"{self._pyro_name} (on Pyro)"), self._pyro_name)
        options = {
            "target_accept_prob": self.target_accept,
            "adapt_mass_matrix": self.adapt_mass_matrix,
            "full_mass": self.dense_mass,
            **self._own_options(),
        }
        return _PyroStepper(lambda: pyro_kernel(potential_fn=potential, **options), potential, warmup_steps)


@dataclass(frozen=True)
class NUTS(_Hamiltonian):
    """The No-U-Turn sampler (Pyro's) on the whitened unconstrained θ.

    Args:
        target_accept: Target acceptance probability of the step-size adaptation.
        adapt_mass_matrix: Adapt a mass matrix for ``z`` during warm-up (on top of the whitening).
        dense_mass: Adapt a dense rather than diagonal mass matrix (Pyro's ``full_mass``).
        whiten: Whiten by the ``u``-space Laplace covariance at the mode (recommended; without
            it the mode is still found, but ``W = I``).
        thinning: Iterations per kept draw after warm-up.
        max_tree_depth: At most ``2^depth`` leapfrog steps per draw.
    """

    name: ClassVar[str] = "nuts"
    _pyro_name: ClassVar[str] = "NUTS"
    max_tree_depth: int = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int(self.max_tree_depth, "max_tree_depth")

    def _own_options(self) -> dict:
        return {"max_tree_depth": self.max_tree_depth}


@dataclass(frozen=True)
class HMC(_Hamiltonian):
    """Hamiltonian Monte Carlo (Pyro's) with a fixed number of leapfrog steps.

    Args:
        target_accept: Target acceptance probability of the step-size adaptation.
        adapt_mass_matrix: Adapt a mass matrix for ``z`` during warm-up.
        dense_mass: Adapt a dense rather than diagonal mass matrix.
        whiten: Whiten by the ``u``-space Laplace covariance at the mode.
        thinning: Iterations per kept draw after warm-up.
        num_steps: Leapfrog steps per draw.
    """

    name: ClassVar[str] = "hmc"
    _pyro_name: ClassVar[str] = "HMC"
    num_steps: int = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int(self.num_steps, "num_steps")

    def _own_options(self) -> dict:
        return {"num_steps": self.num_steps}


class _PyroStepper(ChainStepper):
    """A Pyro kernel stepped as Pyro's ``MCMC`` steps it: ``setup``, then ``sample`` per iteration.

    The chain starts from ``z ~ N(0, I)``, a draw of the whitened Laplace approximation, drawn
    from torch's global generator (which the runner has forked and seeded for this chain).
    """

    def __init__(self, build, potential, warmup_steps: int) -> None:
        self.potential = potential
        z0 = torch.randn(potential.space.dimension, dtype=potential.space.dtype)
        self.kernel = build()
        self.kernel.initial_params = {"z": z0}
        self.kernel.setup(warmup_steps)
        self.params = self.kernel.initial_params

    @property
    def step_size(self) -> float:  # type: ignore[override]
        return float(self.kernel.step_size)

    def step(self) -> None:
        """One Pyro ``sample`` call."""
        self.params = self.kernel.sample(self.params)

    def state(self) -> Tensor:
        """``z``."""
        return self.params["z"].reshape(-1)

    def to_theta(self, states: Tensor) -> Tensor:
        """θ of whitened ``z``."""
        with torch.no_grad():
            return self.potential.theta_of_u(self.potential.u_of_z(states.to(self.potential.space.dtype)))

    def statistics(self) -> ChainStatistics:
        """Pyro's acceptance rate and divergences, and the adapted step size."""
        diagnostics = self.kernel.diagnostics()
        self.kernel.cleanup()
        return ChainStatistics(
            acceptance=float(diagnostics["acceptance rate"]),
            divergences=len(diagnostics["divergences"]),
            step_size=self.step_size,
        )
