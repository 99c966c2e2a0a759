r"""MCMC on a reward posterior: Pyro's NUTS or HMC over an unconstrained, whitened θ, or elliptical slices.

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

import torch
from torch import Tensor

from torch_mapirl._arguments import as_generator, check_fraction, check_int
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError
from torch_mapirl.inference._chains import counted_chain, iteration_hook, parallel_chains, sum_caches
from torch_mapirl.inference._elliptical import check_blocks, check_elliptical_prior
from torch_mapirl.inference._potential import ParameterSpace, WhitenedPotential, parameter_space
from torch_mapirl.inference._samples import PosteriorSamples

__all__ = ["sample_posterior", "whitened_potential"]

KERNELS = ("nuts", "hmc", "elliptical")


# Eigenvalues of the u-space precision below this fraction of the largest are floored there:
# directions the data leave flat get a wide (but finite) scale, which mass adaptation refines.
_EIGENVALUE_FLOOR = 1e-6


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
    thinning: int = 1,
    blocks=None,
    adapt_mass_matrix: bool = True,
    dense_mass: bool = False,
    processes: int = 1,
    progress: bool | None = None,
    callback=None,
    warn: bool = True,
) -> PosteriorSamples:
    r"""Draw from ``P(θ | X)`` with Pyro's NUTS (or HMC) on the whitened unconstrained θ.

    Args:
        posterior: The posterior; a proper prior is needed (a box, or a Gaussian/Laplace prior).
        num_samples: Draws kept per chain after warm-up.
        warmup_steps: Warm-up iterations per chain (NUTS/HMC: step-size and mass adaptation;
            elliptical: burn-in only).
        num_chains: Independent chains, each started from its own draw of the whitened
            Laplace approximation (so R-hat compares dispersed starts).
        kernel: ``"nuts"``, ``"hmc"`` (Pyro's), or ``"elliptical"``: elliptical slice sampling
            (Murray, Adams & MacKay 2010), with no gradient and no step size. Use it
            where NUTS's step size collapses (a sharp likelihood, β ≥ 10 at γ = 0.99): each
            iteration costs a few likelihood solves and always moves. Its ellipses are drawn
            from the prior (an unbounded Gaussian prior exactly, a boxed prior through a
            Gaussian of its moments), so it suits posteriors no narrower than the prior by
            orders of magnitude; warm-up is burn-in only.
        generator: The only source of randomness: a ``torch.Generator`` or an int seed (a fresh
            seed-0 generator when omitted).
        initial: θ ``(d,)`` from which the ``u``-space mode is searched; the posterior's current
            parameters when omitted.
        whiten: Whiten with the ``u``-space Laplace covariance (recommended; without it the
            mode is still found but ``W = I``).
        target_accept: NUTS/HMC target acceptance probability for step-size adaptation.
        max_tree_depth: NUTS tree-depth cap (at most ``2^depth`` leapfrog steps per draw).
        num_steps: HMC leapfrog steps per draw.
        thinning: Iterations per kept draw after warm-up (``num_samples · thinning`` are run).
        blocks (int | Sequence[Sequence[int]] | None): The elliptical sampler only: each
            iteration sweeps the coordinates in this many blocks of a fresh random partition,
            one ellipse per block with the rest held; or in the blocks of a fixed partition given
            as coordinate lists (e.g. the features of one region each). ``None`` (default):
            ``round(√d)`` random blocks, which on the toy-text posteriors gave the worst coordinate
            3–26× the effective draws per evaluation of one ellipse through all ``d`` (``1``),
            whose moves must clear every wall of a sharp likelihood at once.
        adapt_mass_matrix: Adapt a diagonal mass matrix for ``z`` during warm-up (on top of
            the whitening).
        dense_mass: Adapt a dense rather than diagonal mass matrix (Pyro's ``full_mass``).
        processes: Run chains in this many spawned worker processes (1: one after another
            here). Draws are the same either way; each worker starts with an empty region
            cache, and ``callback.on_iteration`` is not called from workers.
        progress (bool | str | None): ``True``: Pyro's progress bar; ``"lines"``: a line every
            10 s per chain with the time left (`progress_lines`);
            ``False``: nothing; ``None`` (default): the bar on a terminal, lines elsewhere.
        callback (object | None): An object with ``on_iteration(chain, iteration, step_size)`` and/or
            ``on_end(samples)`` (e.g. [`MCMCLogger`][torch_mapirl.fitting.MCMCLogger]).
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
        ArgumentError: A count is not a positive int, the kernel is unknown, or the prior is
            flat (``None``), which leaves the posterior improper in directions the data ignore,
            or ``kernel="elliptical"`` meets a prior that is neither an unbounded Gaussian nor
            boxed.
        NonFiniteError: The log posterior became non-finite during sampling.
    """
    if not isinstance(posterior, LogPosterior):
        raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
    check_int(num_samples, "num_samples")
    check_int(warmup_steps, "warmup_steps", minimum=0)
    check_int(num_chains, "num_chains")
    check_int(processes, "processes")
    if kernel not in KERNELS:
        raise ArgumentError(f"kernel must be one of {KERNELS}; got {kernel!r}")
    if posterior.prior is None:
        raise ArgumentError(
            "sample_posterior needs a proper prior: posterior.prior is None (flat and improper); "
            "use a UniformPrior box or a Gaussian/Laplace prior"
        )
    if kernel == "elliptical":
        check_elliptical_prior(posterior.prior)
    elif blocks is not None:
        raise ArgumentError(f"blocks applies to kernel='elliptical' only; got blocks={blocks!r} with kernel={kernel!r}")
    target_accept = check_fraction(target_accept, "target_accept")
    check_int(max_tree_depth, "max_tree_depth")
    check_int(thinning, "thinning")
    generator = as_generator(0 if generator is None else generator)
    if progress not in (None, True, False, "lines"):
        raise ArgumentError(f"progress must be True, False, 'lines' or None; got {progress!r}")
    progress = (True if sys.stderr.isatty() else "lines") if progress is None else progress
    start = time.perf_counter()
    space = parameter_space(posterior)
    blocks = check_blocks(blocks, space.dimension) if kernel == "elliptical" else 1
    initial = posterior.theta().detach() if initial is None else torch.as_tensor(initial, dtype=space.dtype)
    potential = whitened_potential(posterior, space, initial.reshape(-1), whiten)
    seeds = [int(torch.randint(0, 2**62, (1,), generator=generator)) for _ in range(num_chains)]
    options = {
        "kernel": kernel,
        "num_samples": num_samples,
        "warmup_steps": warmup_steps,
        "target_accept_prob": target_accept,
        "adapt_mass_matrix": adapt_mass_matrix,
        "full_mass": dense_mass,
        "max_tree_depth": max_tree_depth,
        "num_steps": num_steps,
        "thinning": thinning,
        "blocks": blocks,
        "progress": progress,
        "num_chains": num_chains,
    }
    if processes > 1:
        runs = parallel_chains(posterior, potential, seeds, options, processes)
    else:
        runs = [
            counted_chain(potential, seed, {**options, "chain": i}, iteration_hook(callback, i))
            for i, seed in enumerate(seeds)
        ]
    chains = [run[0] for run in runs]
    samples = PosteriorSamples(
        samples=torch.stack([c.theta for c in chains]),
        kernel=kernel,
        acceptance=torch.tensor([c.acceptance for c in chains], dtype=torch.float64),
        divergences=torch.tensor([c.divergences for c in chains], dtype=torch.int64),
        step_size=torch.tensor([c.step_size for c in chains], dtype=torch.float64),
        elapsed=time.perf_counter() - start,
        potential_calls=sum(run[1] for run in runs),
        cache=sum_caches([run[2] for run in runs]),
        warmup_steps=warmup_steps,
        seed=seeds[0],
        extra={
            "chain_seeds": seeds,
            "whitened": whiten,
            "max_tree_depth": max_tree_depth,
            "thinning": thinning,
        }
        | (_slice_costs(chains) if kernel == "elliptical" else {}),
    )
    if warn:
        samples.warn_if_unreliable("sample_posterior")
    if callable(getattr(callback, "on_end", None)):
        callback.on_end(samples)
    return samples


def _slice_costs(chains) -> dict:
    """The elliptical sampler's cost per chain: evaluations per iteration, and slice updates in one."""
    return {"evaluations_per_iteration": [c.evaluations for c in chains], "blocks": chains[0].blocks}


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
