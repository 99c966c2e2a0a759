r"""MCMC on a reward posterior: a kernel's chains (NUTS, HMC, elliptical slices) over the posterior's θ.

The log posterior is continuous and piecewise smooth in θ (smooth inside each optimality
region), and its gradient is the one-solve adjoint of [`OptimalQ`][torch_mapirl.OptimalQ], cheap on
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

import sys
import time
from dataclasses import asdict

import torch
from torch import Tensor

from torch_mapirl._arguments import as_generator, check_int
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError
from torch_mapirl.inference._chains import ChainPlan, callback_hook, counted_chain, parallel_chains, sum_caches
from torch_mapirl.inference._kernels import Kernel, check_kernel
from torch_mapirl.inference._potential import ParameterSpace, WhitenedPotential, parameter_space
from torch_mapirl.inference._samples import PosteriorSamples

__all__ = ["sample_posterior", "whitened_potential"]


# Eigenvalues of the u-space precision below this fraction of the largest are floored there:
# directions the data leave flat get a wide (but finite) scale, which mass adaptation refines.
_EIGENVALUE_FLOOR = 1e-6


def sample_posterior(
    posterior: LogPosterior,
    num_samples: int,
    *,
    warmup_steps: int,
    kernel: Kernel | None = None,
    num_chains: int = 4,
    generator: torch.Generator | int | None = None,
    processes: int = 1,
    progress: bool | str | None = None,
    callback=None,
    warn: bool = True,
) -> PosteriorSamples:
    r"""Draw from ``P(θ | X)`` with a kernel: NUTS (default), HMC, elliptical slices or PolicyWalk.

    Every kernel's chains run through one loop. Where the kernel asks for it
    (``kernel.needs_mode``; NUTS and HMC do), the ``u``-space mode is searched from the
    posterior's current parameters first and, with ``kernel.needs_whitening``, ``u`` is
    whitened by the Laplace covariance there; each chain then starts from its own draw of that
    Gaussian (so R-hat compares dispersed starts).

    Args:
        posterior: The posterior; a proper prior is needed (a box, or a Gaussian/Laplace prior).
        num_samples: Draws kept per chain after warm-up.
        warmup_steps: Warm-up iterations per chain (NUTS/HMC: step-size and mass adaptation;
            elliptical: burn-in only).
        kernel: [`NUTS`][torch_mapirl.inference.NUTS] (``None``: ``NUTS()``),
            [`HMC`][torch_mapirl.inference.HMC],
            [`EllipticalSlice`][torch_mapirl.inference.EllipticalSlice] or
            [`PolicyWalk`][torch_mapirl.inference.PolicyWalk], with its own settings
            (thinning, blocks, target acceptance, ...).
        num_chains: Independent chains.
        generator: The only source of randomness: a ``torch.Generator`` or an int seed (a fresh
            seed-0 generator when omitted).
        processes: Run chains in this many spawned worker processes (1: one after another
            here). Draws are the same either way; each worker starts with an empty region
            cache, and ``callback.on_iteration`` is not called from workers.
        progress: ``True``: a progress bar per chain; ``"lines"``: a line every 10 s per chain
            with the time left (`progress_lines`); ``False``: nothing; ``None`` (default): the
            bar on a terminal, lines elsewhere.
        callback (object | None): An object with ``on_iteration(chain, iteration, step_size)`` and/or
            ``on_end(samples)`` (e.g. [`MCMCLogger`][torch_mapirl.inference.MCMCLogger]).
        warn: After sampling, raise a [`SamplerWarning`][torch_mapirl.errors.SamplerWarning] that names
            every problem [`PosteriorSamples.problems`][] finds (R-hat > 1.01, bulk ESS
            below 100 per chain, divergences, a collapsed step size, trees at the depth cap,
            coordinates that never moved). ``False`` for callers that report the diagnostics
            themselves.

    Returns:
        [`PosteriorSamples`][] in θ-space, ``(chains, draws, d)``.

    Warns:
        SamplerWarning: The draws are not reliable yet (with ``warn=True``).

    Raises:
        ArgumentError: A count is not a positive int, ``kernel`` is not a kernel object (a
            kernel's name is refused with the object to write instead), the prior is flat
            (``None``), which leaves the posterior improper in directions the data ignore, or the
            kernel refuses the posterior (`EllipticalSlice` meets a prior that is neither an
            unbounded Gaussian nor boxed).
        NonFiniteError: The log posterior became non-finite during sampling.
    """
    if not isinstance(posterior, LogPosterior):
        raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
    check_int(num_samples, "num_samples")
    check_int(warmup_steps, "warmup_steps", minimum=0)
    check_int(num_chains, "num_chains")
    check_int(processes, "processes")
    kernel = check_kernel(kernel)
    if posterior.prior is None:
        raise ArgumentError(
            "sample_posterior needs a proper prior: posterior.prior is None (flat and improper); "
            "use a UniformPrior box or a Gaussian/Laplace prior"
        )
    generator = as_generator(0 if generator is None else generator)
    if progress not in (None, True, False, "lines"):
        raise ArgumentError(f"progress must be True, False, 'lines' or None; got {progress!r}")
    progress = (True if sys.stderr.isatty() else "lines") if progress is None else progress
    start = time.perf_counter()
    space = parameter_space(posterior)
    kernel = kernel.check(posterior, space.dimension)
    if kernel.needs_mode:
        potential = whitened_potential(posterior, space, posterior.theta().detach(), kernel.needs_whitening)
    else:
        potential = WhitenedPotential(posterior, space, torch.zeros(space.dimension, dtype=space.dtype), None)
    seeds = [int(torch.randint(0, 2**62, (1,), generator=generator)) for _ in range(num_chains)]
    plan = ChainPlan(warmup_steps, num_samples, num_chains, progress)
    if processes > 1:
        runs = parallel_chains(posterior, potential, kernel, seeds, plan, processes)
    else:
        runs = [
            counted_chain(kernel, potential, seed, plan, i, callback_hook(callback, i)) for i, seed in enumerate(seeds)
        ]
    statistics = [run[0].statistics for run in runs]
    samples = PosteriorSamples(
        samples=torch.stack([run[0].theta for run in runs]),
        kernel=kernel.name,
        acceptance=torch.tensor([c.acceptance for c in statistics], dtype=torch.float64),
        divergences=torch.tensor([c.divergences for c in statistics], dtype=torch.int64),
        step_size=torch.tensor([c.step_size for c in statistics], dtype=torch.float64),
        elapsed=time.perf_counter() - start,
        potential_calls=sum(run[1] for run in runs),
        cache=sum_caches([run[2] for run in runs]),
        warmup_steps=warmup_steps,
        seed=seeds[0],
        extra=_settings(kernel, seeds, statistics),
    )
    if warn:
        samples.warn_if_unreliable("sample_posterior")
    if callable(getattr(callback, "on_end", None)):
        callback.on_end(samples)
    return samples


def _settings(kernel: Kernel, seeds: list[int], statistics: list) -> dict:
    """``PosteriorSamples.extra``: the chains' seeds, the kernel's settings and its costs."""
    out = {"chain_seeds": seeds, "whitened": kernel.needs_whitening, **asdict(kernel)}
    if kernel.name == "elliptical":  # evaluations per iteration, and slice updates in one
        out |= {"evaluations_per_iteration": [c.evaluations for c in statistics], "blocks": statistics[0].blocks}
    return out


def whitened_potential(
    posterior: LogPosterior, space: ParameterSpace, initial: Tensor, whiten: bool = True
) -> WhitenedPotential:
    """The potential centred at the ``u``-space mode, whitened by its Laplace covariance.

    ``z ∼ N(0, I)`` mapped through ``θ(center + W z)`` is the Laplace approximation in the
    unconstrained space: unlike [`laplace`][torch_mapirl.laplace], it stays non-degenerate when
    the MAP sits on the box, because the bijection's Jacobian pulls the ``u``-mode inside.

    Args:
        posterior: The posterior.
        space: Its [`ParameterSpace`][].
        initial: θ from which the mode is searched.
        whiten: Compute ``W`` (else ``W = I``).

    Returns:
        The `WhitenedPotential`.
    """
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
