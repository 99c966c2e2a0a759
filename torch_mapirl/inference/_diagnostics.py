r"""Diagnostics that speak: what is wrong with a set of draws, in words a user acts on, and a summary table.

[`sampler_problems`][] lists what makes draws unreliable. ``sample_posterior`` (and
PolicyWalk) raise them as one [`SamplerWarning`][torch_mapirl.errors.SamplerWarning] before the user
reads any number. The checks:

* **R-hat** (rank-normalized split R-hat, Vehtari et al. 2021) above 1.01 in any coordinate: the
  chains disagree;
* **ESS** (the bulk effective sample size of Vehtari et al. 2021) below 100 per chain in any
  coordinate: too few independent draws for a mean or a quantile;
* **divergences**: the integrator left the posterior's typical set, and the draws near the
  divergence are biased;
* **a collapsed step size** (below 10⁻³ in the whitened space, where a healthy NUTS step is
  of order 0.1–1): the sampler crawls, usually at a kink or a funnel;
* **trees at the depth cap**: NUTS spent on average more than half of the ``2^depth − 1``
  leapfrog steps its cap allows, so many trajectories were cut short;
* **coordinates that never moved**, or fewer than 4 draws per chain (too few to judge).

[`coordinate_summary`][] and [`summary_table`][] give per-coordinate mean, sd, 5%/50%/95%
quantiles, the Monte Carlo standard errors of the mean and sd, bulk and tail ESS and R-hat: the
columns of ArviZ's ``summary``, with equal-tailed quantiles in place of its HDI. Every number comes
from `torch_mapirl.inference._convergence`, which agrees with ArviZ to 1e-8.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.inference._convergence import MIN_DRAWS, convergence_columns, ess_bulk, rhat_rank

__all__ = [
    "sampler_problems",
    "coordinate_summary",
    "summary_table",
    "MAX_RHAT",
    "MIN_ESS_PER_CHAIN",
    "MIN_STEP_SIZE",
    "MAX_SLICE_EVALUATIONS",
]

#: Split R-hat above this in any coordinate is a problem (Vehtari et al. 2021).
MAX_RHAT = 1.01
#: Bulk ESS below this many per chain in any coordinate is a problem.
MIN_ESS_PER_CHAIN = 100
#: An adapted step size below this (whitened space) counts as collapsed.
MIN_STEP_SIZE = 1e-3
#: Elliptical slice updates needing more evaluations than this on average barely move: the
#: bracket has shrunk by about e^-10 of the ellipse each time.
MAX_SLICE_EVALUATIONS = 12


def _moved(draws: Tensor) -> Tensor:
    """``(d,)``: whether any draw of each coordinate differs from the others."""
    flat = draws.reshape(-1, draws.shape[-1])
    return flat.amax(0) > flat.amin(0)


def _worst(values: Tensor, largest: bool) -> tuple[int, float]:
    index = int(values.argmax() if largest else values.argmin())
    return index, float(values[index])


def sampler_problems(
    draws: Tensor,
    *,
    divergences: int = 0,
    step_size: Tensor | None = None,
    leapfrog_per_iteration: float | None = None,
    max_tree_depth: int | None = None,
    slice_evaluations: float | None = None,
) -> list[str]:
    """What makes these draws unreliable, one sentence per problem (empty when none is seen).

    Args:
        draws: ``(chains, draws, d)``.
        divergences: Divergent transitions over all chains.
        step_size: ``(chains,)`` adapted step sizes (``None`` for a sampler that adapts none).
        leapfrog_per_iteration: Mean gradient evaluations per NUTS iteration, if known.
        max_tree_depth: NUTS's tree-depth cap, if NUTS ran.
        slice_evaluations: Mean log-density evaluations per elliptical slice update (one block
            of one iteration), if it ran.

    Returns:
        The sentences.
    """
    problems = _mixing_problems(draws, _moved(draws))
    if divergences > 0:
        problems.append(
            f"{divergences} divergent transitions: the integrator left the typical set and the draws near them "
            "are biased; raise the kernel's target_accept (NUTS(target_accept=0.95)) or reparameterize"
        )
    if step_size is not None:
        sizes = step_size[torch.isfinite(step_size)]
        if sizes.numel() and float(sizes.min()) < MIN_STEP_SIZE:
            problems.append(
                f"the adapted step size collapsed to {float(sizes.min()):.2g} (< {MIN_STEP_SIZE}): the sampler "
                "crawls. Where the likelihood is sharp (a Boltzmann beta of 10 or more with a discount near 1) "
                "the curvature one Laplace standard deviation from the MAP is 10^2-10^4 times the MAP's, which "
                "no single step size or mass matrix fits (benchmarks/posterior_geometry.py measures it). Sample "
                "with kernel=EllipticalSlice() (no step size), a smaller beta, or PolicyWalk; the Laplace "
                "approximation is narrower than such a posterior in some directions"
            )
    return problems + _cost_problems(leapfrog_per_iteration, max_tree_depth, slice_evaluations)


def _cost_problems(leapfrog: float | None, max_tree_depth: int | None, slice_evaluations: float | None) -> list[str]:
    """Iterations that were cut short (NUTS at its depth cap) or barely moved (elliptical slices)."""
    problems = []
    if leapfrog is not None and max_tree_depth is not None:
        cap = 2**max_tree_depth - 1
        if leapfrog > 0.5 * cap:
            problems.append(
                f"NUTS took {leapfrog:.0f} leapfrog steps per iteration on average, more than half "
                f"its cap of {cap} (NUTS(max_tree_depth={max_tree_depth})): trajectories were cut short"
            )
    if slice_evaluations is not None and slice_evaluations > MAX_SLICE_EVALUATIONS:
        problems.append(
            f"elliptical slice sampling took {slice_evaluations:.1f} log-density evaluations per slice update "
            f"(> {MAX_SLICE_EVALUATIONS}): the posterior is much narrower than the prior its ellipses are "
            "drawn from, so each move is short; sample with more blocks, more thinning, or NUTS()"
        )
    return problems


def _mixing_problems(draws: Tensor, moved: Tensor) -> list[str]:
    """Coordinates that never moved, the worst R-hat and the worst bulk ESS, where they fail."""
    chains, n = draws.shape[0], draws.shape[1]
    problems: list[str] = []
    if not bool(moved.all()):
        stuck = (~moved).nonzero().flatten().tolist()
        problems.append(f"coordinates {stuck[:5]}{'…' if len(stuck) > 5 else ''} never moved: no chain explored them")
    if n < MIN_DRAWS:
        problems.append(f"only {n} draws per chain: at least {MIN_DRAWS} are needed to judge mixing at all")
        return problems
    if not bool(moved.any()):
        return problems
    rhat = rhat_rank(draws)
    if chains > 1:
        index, value = _worst(torch.where(moved, rhat, torch.full_like(rhat, -math.inf)), True)
        if value > MAX_RHAT:
            problems.append(
                f"R-hat is {value:.3g} at coordinate {index} (> {MAX_RHAT}): the {chains} chains disagree "
                "and have not mixed; run longer (more warmup_steps and draws)"
            )
    ess = ess_bulk(draws)
    index, value = _worst(torch.where(moved, ess, torch.full_like(ess, math.inf)), False)
    if value < MIN_ESS_PER_CHAIN * chains:
        problems.append(
            f"bulk ESS is {value:.3g} at coordinate {index} (< {MIN_ESS_PER_CHAIN} per chain, "
            f"{MIN_ESS_PER_CHAIN * chains} for {chains}): too few independent draws for means or quantiles"
        )
    return problems


def coordinate_summary(draws: Tensor) -> dict[str, Tensor]:
    """Per-coordinate mean, sd, 5%/50%/95% quantiles, MCSE of the mean and sd, bulk and tail ESS, R-hat.

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``{"mean", "sd", "5%", "50%", "95%", "mcse_mean", "mcse_sd", "ess_bulk", "ess_tail",
        "r_hat"}`` of ``(d,)`` tensors (``r_hat`` NaN with one chain, as in ArviZ).

    Raises:
        ArgumentError: Fewer than 4 draws per chain or a non-finite draw (named).
    """
    columns = convergence_columns(draws)  # checks the draws first
    draws = draws.detach().double()
    flat = draws.reshape(-1, draws.shape[-1])
    quantiles = torch.quantile(flat, torch.tensor([0.05, 0.5, 0.95], dtype=flat.dtype), dim=0)
    return {
        "mean": flat.mean(0),
        "sd": flat.std(0),
        "5%": quantiles[0],
        "50%": quantiles[1],
        "95%": quantiles[2],
        **columns,
    }


def summary_table(columns: dict[str, Tensor], names: list[str] | None = None) -> str:
    """[`coordinate_summary`][]'s columns as a fixed-width table, one row per coordinate.

    Args:
        columns: What [`coordinate_summary`][] returns.
        names: Row names (``θ[0]``, ``θ[1]``, … by default).

    Returns:
        The table: ESS as whole numbers, the rest to three decimals.

    Raises:
        ArgumentError: ``names`` does not give one name per coordinate.
    """
    d = columns["mean"].shape[0]
    names = [f"θ[{i}]" for i in range(d)] if names is None else [str(name) for name in names]
    if len(names) != d:
        raise ArgumentError(f"names must give {d} coordinate names; got {len(names)}")
    width = max(8, *(len(name) for name in names))
    header = f"{'':>{width}} " + " ".join(f"{key:>9}" for key in columns)
    rows = [header]
    for i in range(d):
        cells = " ".join(
            f"{float(columns[key][i]):>9.0f}" if key.startswith("ess") else f"{float(columns[key][i]):>9.3f}"
            for key in columns
        )
        rows.append(f"{names[i]:>{width}} {cells}")
    return "\n".join(rows)
