r"""Gradient MCMC on a reward posterior: Pyro's NUTS or HMC over an unconstrained, whitened θ.

The log posterior is continuous and piecewise smooth in θ (smooth inside each optimality
region), and its gradient is the one-solve adjoint of :class:`~torch_mapirl.OptimalQ`, cheap on
a region-cache hit. Three steps make Pyro's samplers efficient on it:

1. **Unconstrained space.** A box prior's θ is reached through the bijection
   ``θ = biject_to(interval(low, high))(u)`` (a scaled sigmoid), whose log-Jacobian joins the
   log density of ``u``; without a box ``u = θ``.
2. **Whitening.** The posterior of a sharp likelihood (β = 100) is badly scaled, which makes
   NUTS trajectories long. The mode of the ``u``-space density is found (L-BFGS) and ``u`` is
   written as ``u = u_mode + W z`` with ``W Wᵀ`` the inverse of the exact ``u``-space Hessian
   there (the Laplace covariance, eigenvalues floored): Pyro samples ``z`` with a diagonal mass
   matrix adapted on top. A linear map has a constant Jacobian, so the target is unchanged.
3. **Seeded chains.** Each chain's randomness comes from a seed drawn from ``generator``;
   torch's global generator is forked around the run, so nothing outside is changed and the
   same seed gives the same draws bit for bit.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.distributions import biject_to, constraints

from torch_mapirl.arguments import check_int
from torch_mapirl.errors import ArgumentError, NonFiniteError
from torch_mapirl.inference.potential import ParameterSpace, log_posterior_function, parameter_space
from torch_mapirl.inference.samples import PosteriorSamples
from torch_mapirl.posterior import LogPosterior
from torch_mapirl.solve import CacheInfo

__all__ = ["sample_posterior", "WhitenedPotential"]

KERNELS = ("nuts", "hmc")

# Eigenvalues of the u-space precision below this fraction of the largest are floored there:
# directions the data leave flat get a wide (but finite) scale, which mass adaptation refines.
_EIGENVALUE_FLOOR = 1e-6


class WhitenedPotential:
    r"""``z ↦ −log p(u(z))``: the negative log density of the whitened, unconstrained parameters.

    Args:
        posterior: The posterior.
        space: Its :class:`ParameterSpace`.
        center: ``(d,)`` the ``u`` at ``z = 0``.
        whitening: ``(d, d)`` ``W`` in ``u = center + W z`` (identity when ``None``).
    """

    def __init__(self, posterior: LogPosterior, space: ParameterSpace, center: Tensor, whitening: Tensor | None):
        self.space = space
        self.log_posterior = log_posterior_function(posterior, space)
        self.transform = biject_to(constraints.interval(space.low, space.high)) if space.bounded else None
        self.center = center
        self.whitening = whitening
        self.calls = 0

    def theta_of_u(self, u: Tensor) -> Tensor:
        """θ of unconstrained ``u``."""
        return u if self.transform is None else self.transform(u)

    def u_of_theta(self, theta: Tensor) -> Tensor:
        """Unconstrained ``u`` of θ (θ strictly inside the box)."""
        return theta if self.transform is None else self.transform.inv(theta)

    def u_of_z(self, z: Tensor) -> Tensor:
        """``u = center + W z``."""
        return self.center + (z if self.whitening is None else z @ self.whitening.T)

    def log_density_u(self, u: Tensor) -> Tensor:
        """``log P(θ(u) | X) + log|dθ/du|``."""
        theta = self.theta_of_u(u)
        value = self.log_posterior(theta)
        if self.transform is not None:
            value = value + self.transform.log_abs_det_jacobian(u, theta).sum()
        return value

    def __call__(self, params: dict) -> Tensor:
        """Pyro's potential: ``−log p(u(z))`` for ``params = {"z": z}``.

        Raises:
            NonFiniteError: The log density is NaN or infinite (θ and the call are named).
        """
        self.calls += 1
        z = params["z"]
        value = self.log_density_u(self.u_of_z(z))
        number = float(value.detach())
        if not math.isfinite(number):
            theta = self.theta_of_u(self.u_of_z(z.detach()))
            raise NonFiniteError(
                f"the log posterior is {number} at potential call {self.calls} "
                f"(θ[:5] = {theta[:5].tolist()}); the potential must stay finite"
            )
        return -value


@dataclass(frozen=True)
class _Chain:
    """One chain's draws and statistics."""

    theta: Tensor
    acceptance: float
    divergences: int
    step_size: float


def sample_posterior(
    posterior: LogPosterior,
    num_samples: int,
    *,
    warmup_steps: int,
    num_chains: int = 4,
    kernel: str = "nuts",
    generator: torch.Generator | None = None,
    initial: Tensor | None = None,
    whiten: bool = True,
    target_accept: float = 0.8,
    max_tree_depth: int = 10,
    num_steps: int = 10,
    adapt_mass_matrix: bool = True,
    dense_mass: bool = False,
    progress: bool | None = None,
    callback=None,
) -> PosteriorSamples:
    r"""Draw from ``P(θ | X)`` with Pyro's NUTS (or HMC) on the whitened unconstrained θ.

    Args:
        posterior: The posterior; a proper prior is needed (a box, or a Gaussian/Laplace prior).
        num_samples: Draws kept per chain after warm-up.
        warmup_steps: Warm-up iterations per chain (step-size and diagonal mass adaptation).
        num_chains: Independent chains, each started from its own draw of the whitened
            Laplace approximation (so R-hat compares dispersed starts).
        kernel: ``"nuts"`` or ``"hmc"``.
        generator: The only source of randomness (a fresh seed-0 generator when omitted).
        initial: θ ``(d,)`` from which the ``u``-space mode is searched; the posterior's current
            parameters when omitted.
        whiten: Whiten with the ``u``-space Laplace covariance (recommended; without it the
            mode is still found but ``W = I``).
        target_accept: NUTS/HMC target acceptance probability for step-size adaptation.
        max_tree_depth: NUTS tree-depth cap (at most ``2^depth`` leapfrog steps per draw).
        num_steps: HMC leapfrog steps per draw.
        adapt_mass_matrix: Adapt a diagonal mass matrix for ``z`` during warm-up (on top of
            the whitening).
        dense_mass: Adapt a dense rather than diagonal mass matrix (Pyro's ``full_mass``).
        progress: Show Pyro's progress bar; by default only on a terminal.
        callback: An object with ``on_iteration(chain, iteration, step_size)`` and/or
            ``on_end(samples)`` (e.g. :class:`~torch_mapirl.logger.MCMCLogger`).

    Returns:
        :class:`PosteriorSamples` in θ-space, ``(chains, draws, d)``.

    Raises:
        ArgumentError: A count is not a positive int, the kernel is unknown, or the prior is
            flat (``None``), which leaves the posterior improper in directions the data ignore.
        NonFiniteError: The log posterior became non-finite during sampling.
    """
    check_int(num_samples, "num_samples")
    check_int(warmup_steps, "warmup_steps", minimum=0)
    check_int(num_chains, "num_chains")
    if kernel not in KERNELS:
        raise ArgumentError(f"kernel must be one of {KERNELS}; got {kernel!r}")
    if posterior.prior is None:
        raise ArgumentError(
            "sample_posterior needs a proper prior: posterior.prior is None (flat and improper); "
            "use a UniformPrior box or a Gaussian/Laplace prior"
        )
    if not 0.0 < target_accept < 1.0:
        raise ArgumentError(f"target_accept must lie in (0, 1); got {target_accept!r}")
    generator = generator if generator is not None else torch.Generator().manual_seed(0)
    progress = sys.stderr.isatty() if progress is None else progress
    start = time.perf_counter()
    before = posterior.likelihood.cache_info()
    space = parameter_space(posterior)
    initial = posterior.theta().detach() if initial is None else torch.as_tensor(initial, dtype=space.dtype)
    potential = _whitened_potential(posterior, space, initial.reshape(-1), whiten)
    seeds = [int(torch.randint(0, 2**62, (1,), generator=generator)) for _ in range(num_chains)]
    chains = []
    options = {
        "target_accept_prob": target_accept,
        "adapt_mass_matrix": adapt_mass_matrix,
        "full_mass": dense_mass,
        "max_tree_depth": max_tree_depth,
        "num_steps": num_steps,
    }
    for index, seed in enumerate(seeds):
        hook = _iteration_hook(callback, index)
        chains.append(_run_chain(potential, kernel, num_samples, warmup_steps, seed, options, progress, hook))
    samples = PosteriorSamples(
        samples=torch.stack([c.theta for c in chains]),
        kernel=kernel,
        acceptance=torch.tensor([c.acceptance for c in chains], dtype=torch.float64),
        divergences=torch.tensor([c.divergences for c in chains], dtype=torch.int64),
        step_size=torch.tensor([c.step_size for c in chains], dtype=torch.float64),
        elapsed=time.perf_counter() - start,
        potential_calls=potential.calls,
        cache=_cache_difference(before, posterior.likelihood.cache_info()),
        warmup_steps=warmup_steps,
        seed=seeds[0],
        extra={"chain_seeds": seeds, "whitened": whiten},
    )
    if callable(getattr(callback, "on_end", None)):
        callback.on_end(samples)
    return samples


def _iteration_hook(callback, chain: int):
    """Pyro's ``hook_fn`` forwarding each iteration's step size to ``callback``."""
    if not callable(getattr(callback, "on_iteration", None)):
        return None

    def hook(kernel, params, stage, iteration) -> None:
        callback.on_iteration(chain, iteration, float(kernel.step_size))

    return hook


def _whitened_potential(posterior: LogPosterior, space: ParameterSpace, initial: Tensor, whiten: bool):
    """The potential centred at the ``u``-space mode, whitened by its Laplace covariance."""
    potential = WhitenedPotential(posterior, space, torch.zeros(space.dimension, dtype=space.dtype), None)
    u = potential.u_of_theta(_inside(initial, space))
    mode = _u_mode(potential, u)
    potential.center = mode
    if whiten:
        precision = -torch.autograd.functional.hessian(potential.log_density_u, mode)
        precision = (precision + precision.T) / 2
        eigenvalues, vectors = torch.linalg.eigh(precision)
        floor = max(_EIGENVALUE_FLOOR * float(eigenvalues.abs().max()), _prior_curvature(posterior, potential, mode))
        potential.whitening = vectors * eigenvalues.clamp_min(floor).rsqrt()
    potential.calls = 0
    return potential


def _prior_curvature(posterior: LogPosterior, potential: WhitenedPotential, mode: Tensor) -> float:
    """The smallest curvature of the prior (with the bijection's Jacobian) in ``u``-space at ``mode``.

    The posterior is no wider than its prior in any direction, so no whitened direction needs
    a scale beyond the prior's: directions the likelihood leaves flat (or whose curvature the
    mode's region understates at a kink) get the prior's width.
    """

    def log_prior_u(u: Tensor) -> Tensor:
        theta = potential.theta_of_u(u)
        value = posterior.prior(theta, enforce_support=False)
        if potential.transform is not None:
            value = value + potential.transform.log_abs_det_jacobian(u, theta).sum()
        return value

    curvature = -torch.autograd.functional.hessian(log_prior_u, mode).diagonal()
    return max(float(curvature.min()), 0.0)


def _inside(theta: Tensor, space: ParameterSpace) -> Tensor:
    """θ moved strictly inside the box (a bound maps to an infinite ``u``)."""
    if not space.bounded:
        return theta
    width = space.high - space.low
    return theta.clamp(space.low + 1e-6 * width, space.high - 1e-6 * width)


def _u_mode(potential: WhitenedPotential, u: Tensor, max_iterations: int = 200) -> Tensor:
    """The mode of the ``u``-space log density, by L-BFGS from ``u``."""
    u = u.clone().requires_grad_(True)
    optimizer = torch.optim.LBFGS(
        [u], lr=1.0, max_iter=max_iterations, line_search_fn="strong_wolfe", tolerance_grad=1e-10
    )

    def closure() -> Tensor:
        optimizer.zero_grad()
        loss = -potential.log_density_u(u)
        loss.backward()
        return loss

    optimizer.step(closure)
    return u.detach()


def _run_chain(potential, kernel: str, num_samples: int, warmup_steps: int, seed: int, options: dict, progress, hook):
    """One Pyro chain from a draw of the whitened Gaussian, with torch's global RNG forked."""
    from pyro.infer.mcmc import HMC, MCMC, NUTS

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        z0 = torch.randn(potential.space.dimension, dtype=potential.space.dtype)
        shared = {key: options[key] for key in ("target_accept_prob", "adapt_mass_matrix", "full_mass")}
        if kernel == "nuts":
            sampler = NUTS(potential_fn=potential, max_tree_depth=options["max_tree_depth"], **shared)
        else:
            sampler = HMC(potential_fn=potential, num_steps=options["num_steps"], **shared)
        mcmc = MCMC(
            sampler,
            num_samples=num_samples,
            warmup_steps=warmup_steps,
            initial_params={"z": z0},
            disable_progbar=not progress,
            hook_fn=hook,
        )
        mcmc.run()
        diagnostics = mcmc.diagnostics()
    z = mcmc.get_samples()["z"].to(potential.space.dtype)
    with torch.no_grad():
        theta = potential.theta_of_u(potential.u_of_z(z))
    return _Chain(
        theta=theta,
        acceptance=float(diagnostics["acceptance rate"]["chain 0"]),
        divergences=len(diagnostics["divergences"]["chain 0"]),
        step_size=float(sampler.step_size),
    )


def _cache_difference(before: CacheInfo | None, after: CacheInfo | None) -> CacheInfo | None:
    """Counters accumulated between two snapshots (regions and capacity as after)."""
    if before is None or after is None:
        return after
    return CacheInfo(
        hits=after.hits - before.hits,
        misses=after.misses - before.misses,
        solves=after.solves - before.solves,
        factorizations=after.factorizations - before.factorizations,
        tests=after.tests - before.tests,
        regions=after.regions,
        capacity=after.capacity,
    )
