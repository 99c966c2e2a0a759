r"""The evidence ``log P(X) = log ∫ P(X | θ) P(θ) dθ`` by bridge sampling from posterior draws.

Bridge sampling (Meng & Wong 1996; as Gronau et al. 2017's ``bridgesampling`` runs it) estimates a
normalizing constant from draws of the posterior and of a proposal ``g`` that overlaps it: with
``l(u) = log p̃(u) − log g(u)`` for the unnormalized posterior ``p̃`` (prior × likelihood, on the
unconstrained ``u`` with its Jacobian), the optimal bridge function gives the fixed point

``Z ← [ (1/N₂) Σ_j e^{l(ũ_j)} / (s₁ e^{l(ũ_j)} + s₂ Z) ] / [ (1/N₁) Σ_i 1 / (s₁ e^{l(u_i)} + s₂ Z) ]``

over the posterior draws ``u_i`` and the proposal draws ``ũ_j``, ``s₁ = N₁/(N₁ + N₂)``. ``g`` is the
normal fitted to the first half of every chain; the second halves are the bridge's posterior draws
(so that ``g`` does not depend on them). ``N₁`` in ``s₁`` is their effective size, and the error is
Frühwirth-Schnatter's (2004) approximate relative mean squared error, whose posterior term is
divided by the effective size of its own terms (the chains are autocorrelated; the proposal draws
are independent). The standard error of ``log Z`` is the square root of that relative MSE. The
mathematics is in docs/math.md, The evidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.distributions import MultivariateNormal, biject_to, constraints

from torch_mapirl._caller import warn_at_caller
from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError, ConvergenceWarning, NonFiniteError
from torch_mapirl.inference._convergence import check_draws, ess_mean
from torch_mapirl.inference._samples import PosteriorSamples

__all__ = ["Evidence", "log_evidence", "bridge_log_normalizer"]

#: Draws per chain the split needs: a half to fit the proposal and a half to bridge, each of at least 4.
MIN_DRAWS_PER_CHAIN = 8


@dataclass(frozen=True)
class Evidence:
    """A log evidence estimate and its Monte Carlo error.

    Attributes:
        log_evidence: ``log P(X)`` of the posterior as written: its prior's normalized density
            times its likelihood (a probability of the data for the Boltzmann and soft-choice
            likelihoods; for the paper's other likelihoods ``exp(β f)`` is not normalized over
            data, and the value compares priors and β for one likelihood, not likelihoods).
        standard_error: Monte Carlo standard error of ``log_evidence`` (√ relative MSE).
        relative_mse: Frühwirth-Schnatter's approximate relative MSE of the evidence.
        iterations: Fixed-point iterations until ``log Z`` moved less than the tolerance.
        posterior_draws: Posterior draws in the bridge (the chains' second halves).
        effective_draws: Their effective number (the ``N₁`` of the bridge function).
        proposal_draws: Draws from the fitted normal.
    """

    log_evidence: float
    standard_error: float
    relative_mse: float
    iterations: int
    posterior_draws: int
    effective_draws: float
    proposal_draws: int

    def log_bayes_factor(self, other: Evidence) -> tuple[float, float]:
        """``log P(X | this) − log P(X | other)`` and its standard error (independent estimates).

        Args:
            other: The evidence of the competing model (another prior, β or likelihood).
        """
        if not isinstance(other, Evidence):
            raise ArgumentError(f"other must be an Evidence; got {type(other).__name__}")
        return self.log_evidence - other.log_evidence, math.hypot(self.standard_error, other.standard_error)


def log_evidence(
    posterior: LogPosterior,
    samples: PosteriorSamples,
    *,
    proposal_draws: int | None = None,
    generator: torch.Generator | None = None,
    tolerance: float = 1e-10,
    max_iterations: int = 1000,
) -> Evidence:
    """Estimate ``log P(X)`` of ``posterior`` from its draws ``samples`` by bridge sampling.

    Args:
        posterior: The posterior the draws are from; its prior must be proper.
        samples: Draws from [`sample_posterior`][torch_mapirl.sample_posterior] (any kernel; at
            least 8 draws per chain, inside the prior's box).
        proposal_draws: Draws from the fitted normal (default: as many as posterior draws bridge).
        generator: Source of the proposal draws.
        tolerance: Stop the fixed point when ``log Z`` moves less than this.
        max_iterations: Most fixed-point iterations (a warning if reached).

    Returns:
        The [`Evidence`][].

    Raises:
        ArgumentError: A flat prior (the evidence of an improper prior is not defined), draws of
            another dimension, too few draws, or a draw on the box's boundary.
        NonFiniteError: A draw is not finite, or the log posterior is not at a draw.
    """
    if not isinstance(posterior, LogPosterior):
        raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
    if not isinstance(samples, PosteriorSamples):
        raise ArgumentError(f"samples must be PosteriorSamples; got {type(samples).__name__}")
    if posterior.prior is None:
        raise ArgumentError("the evidence needs a proper prior: with a flat prior (None) ∫ P(X | θ) dθ is not defined")
    evaluation = PosteriorEvaluation(posterior)
    space = evaluation.space
    draws = samples.samples.to(space.dtype)
    if draws.dim() != 3 or draws.shape[-1] != space.dimension:
        raise ArgumentError(
            f"samples have draws of shape {tuple(draws.shape)}; the posterior's θ has {space.dimension} entries"
        )
    if draws.shape[1] < MIN_DRAWS_PER_CHAIN:
        raise ArgumentError(
            f"samples have {draws.shape[1]} draws per chain; the evidence needs at least {MIN_DRAWS_PER_CHAIN} "
            "(half of each chain fits the proposal, half bridges)"
        )
    check_draws(draws, "samples.samples")
    transform = biject_to(constraints.interval(space.low, space.high)) if space.bounded else None
    unconstrained = _unconstrained(draws, space, transform)

    def log_density(u: Tensor) -> float:
        theta = u if transform is None else transform(u)
        value = float(evaluation(theta, gradient=False).log_posterior)
        if transform is not None:
            value += float(transform.log_abs_det_jacobian(u, theta).sum())
        return value

    half = draws.shape[1] // 2
    return bridge_log_normalizer(
        log_density,
        unconstrained[:, :half],
        unconstrained[:, half:],
        proposal_draws=proposal_draws,
        generator=generator,
        tolerance=tolerance,
        max_iterations=max_iterations,
    )


def _unconstrained(draws: Tensor, space, transform) -> Tensor:
    """Draws on the unconstrained space; a draw on the box's boundary has none (it is at infinity there)."""
    if transform is None:
        return draws
    bad = ((draws <= space.low) | (draws >= space.high)).nonzero()
    if bad.shape[0]:
        c, t, i = (int(k) for k in bad[0])
        raise ArgumentError(
            f"samples.samples[{c}, {t}, {i}] = {float(draws[c, t, i])} lies on the prior's box: the bridge works "
            "on the unconstrained space, where the boundary is at infinity (a PolicyWalk lattice includes its "
            "ends; use a kernel whose draws stay inside)"
        )
    return transform.inv(draws)


def bridge_log_normalizer(
    log_density,
    fit_draws: Tensor,
    bridge_draws: Tensor,
    *,
    proposal_draws: int | None = None,
    generator: torch.Generator | None = None,
    tolerance: float = 1e-10,
    max_iterations: int = 1000,
) -> Evidence:
    """``log ∫ exp(log_density(u)) du`` by bridge sampling with a normal proposal.

    Args:
        log_density: ``u ↦`` the unnormalized log density (a float) of ``u`` ``(d,)``.
        fit_draws: ``(chains, n, d)`` draws of the density that fit the normal proposal.
        bridge_draws: ``(chains, m, d)`` draws of the density for the bridge (``m ≥ 4``).
        proposal_draws: Draws from the proposal (default ``chains·m``).
        generator: Source of the proposal draws.
        tolerance: Convergence of ``log Z``.
        max_iterations: Most fixed-point iterations.

    Returns:
        The [`Evidence`][] (``log_evidence`` is ``log Z``).
    """
    chains, m, d = bridge_draws.shape
    fit = fit_draws.reshape(-1, d)
    if fit.shape[0] <= d:
        raise ArgumentError(
            f"the proposal is a normal fitted to {fit.shape[0]} draws in {d} dimensions: give more than {d} draws"
        )
    mean = fit.mean(0)
    centred = fit - mean
    covariance = centred.t() @ centred / (fit.shape[0] - 1)
    try:
        proposal = MultivariateNormal(mean, covariance_matrix=(covariance + covariance.t()) / 2)
    except (ValueError, RuntimeError) as error:  # not positive definite: a constant coordinate
        raise ArgumentError(f"the draws' covariance is singular, so no normal proposal fits them ({error})") from error
    n1 = chains * m
    n2 = n1 if proposal_draws is None else int(proposal_draws)
    if n2 < 2:
        raise ArgumentError(f"proposal_draws must be an int >= 2; got {proposal_draws!r}")
    if generator is None:
        generator = torch.Generator().manual_seed(0)
    noise = torch.randn(n2, d, generator=generator, dtype=mean.dtype)
    proposed = mean + noise @ proposal.scale_tril.t()
    posterior_u = bridge_draws.reshape(-1, d)
    l1 = _log_ratios(log_density, posterior_u, proposal)
    l2 = _log_ratios(log_density, proposed, proposal)
    # the bridge's N₁ is the posterior draws' effective number (bridgesampling's use_neff)
    effective = float(torch.median(ess_mean(bridge_draws)).clamp(max=n1))
    s1, s2 = effective / (effective + n2), n2 / (effective + n2)
    log_z, iterations = _fixed_point(l1, l2, s1, s2, tolerance, max_iterations)
    relative_mse = _relative_mse(l1.view(chains, m), l2, log_z, s1, s2)
    return Evidence(
        log_evidence=log_z,
        standard_error=math.sqrt(relative_mse),
        relative_mse=relative_mse,
        iterations=iterations,
        posterior_draws=n1,
        effective_draws=effective,
        proposal_draws=n2,
    )


def _log_ratios(log_density, points: Tensor, proposal: MultivariateNormal) -> Tensor:
    """``log p̃(u) − log g(u)`` at every row of ``points``."""
    target = torch.tensor([log_density(u) for u in points], dtype=points.dtype)
    bad = (~torch.isfinite(target)).nonzero()
    if bad.shape[0]:
        index = int(bad[0])
        raise NonFiniteError(f"the log posterior is {float(target[index])} at bridge point {index}")
    return target - proposal.log_prob(points)


def _fixed_point(l1: Tensor, l2: Tensor, s1: float, s2: float, tolerance: float, max_iterations: int):
    """Meng & Wong's iteration in log space, shifted by the median of ``l1`` so that nothing overflows."""
    shift = float(torch.median(l1))
    a, b = l1 - shift, l2 - shift
    log_s1, log_s2 = math.log(s1), math.log(s2)
    log_r = 0.0
    for iteration in range(1, max_iterations + 1):
        # numerator: mean of e^b / (s1 e^b + s2 r); denominator: mean of 1 / (s1 e^a + s2 r)
        numerator = _log_mean(b - torch.logaddexp(log_s1 + b, torch.full_like(b, log_s2 + log_r)))
        denominator = _log_mean(-torch.logaddexp(log_s1 + a, torch.full_like(a, log_s2 + log_r)))
        updated = float(numerator - denominator)
        if abs(updated - log_r) < tolerance:
            return updated + shift, iteration
        log_r = updated
    warn_at_caller(
        f"bridge sampling: log Z still moved after {max_iterations} iterations; the estimate may be off",
        ConvergenceWarning,
    )
    return log_r + shift, max_iterations


def _log_mean(log_terms: Tensor) -> Tensor:
    return torch.logsumexp(log_terms, 0) - math.log(log_terms.numel())


def _relative_mse(l1: Tensor, l2: Tensor, log_z: float, s1: float, s2: float) -> float:
    """Frühwirth-Schnatter's (2004) approximate relative MSE of the evidence estimate.

    ``f₁ = p/(s₁p + s₂g)`` at the proposal draws (independent) and ``f₂ = g/(s₁p + s₂g)`` at the
    posterior draws, ``p`` the normalized posterior: ``RE² = V(f₁)/(N₂ E(f₁)²) + V(f₂)/(N_eff E(f₂)²)``,
    with ``N_eff`` the effective number of the ``f₂`` terms over the chains.
    """
    f1 = torch.exp(l2 - log_z) / (s1 * torch.exp(l2 - log_z) + s2)
    f2 = 1.0 / (s1 * torch.exp(l1 - log_z) + s2)  # (chains, m)
    term1 = float(f1.var() / (f1.numel() * f1.mean() ** 2))
    effective = float(ess_mean(f2[..., None])[0])
    effective = min(max(effective, 1.0), float(f2.numel()))
    term2 = float(f2.var() / (effective * f2.mean() ** 2))
    return term1 + term2
