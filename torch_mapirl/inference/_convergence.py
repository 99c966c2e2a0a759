r"""Convergence statistics of MCMC draws: bulk and tail ESS, rank-normalized split R-hat, MCSE.

These are the estimators of Vehtari, Gelman, Simpson, Carpenter & Bürkner (2021), "Rank-normalization,
folding, and localization: an improved R-hat for assessing convergence of MCMC", as Stan and ArviZ
compute them; the test suite checks them against ArviZ (``arviz-stats``) to 1e-8 on iid, random-walk
and antithetic chains, four draws, one chain and constant coordinates. Every ESS, R-hat and MCSE the
library prints or warns about comes from here.

What they compute, per coordinate, for draws ``(chains, draws, d)``
(see docs/math.md, Convergence diagnostics):

* **split**: each chain's first and last ``⌊n/2⌋`` draws become two chains (the middle draw of an
  odd-length chain is dropped), so a chain that drifts disagrees with itself;
* **rank normalization**: draws are replaced by ``Φ⁻¹((r − 3/8)/(S + 1/4))`` of their average
  ranks ``r`` over all ``S`` (split) draws, so heavy tails and a box's edges do not distort the
  variance estimates;
* **ESS**: ``S / τ̂`` with ``τ̂ = −1 + 2 Σ ρ̂_t`` summed over Geyer's initial positive sequence of
  paired autocorrelations, made monotone, plus the first lag past it when positive. ``τ̂`` is
  floored at ``1/log₁₀ S``, so an antithetic chain's ESS is at most ``S log₁₀ S`` and never
  negative (an estimator without the truncation and the floor gave −3·10⁵ on antithetic AR(1)
  chains). A coordinate that never moved has ESS ``S``, as in ArviZ;
* **bulk ESS** is the ESS of the rank-normalized split draws; **tail ESS** the smaller ESS of the
  indicators ``θ ≤ q₀.₀₅`` and ``θ ≤ q₀.₉₅`` (split); **mean ESS** the ESS of the split draws
  themselves, which gives the Monte Carlo standard error of the mean, ``sd/√ESS_mean``;
* **R-hat** is the larger of the split R-hat of the rank-normalized draws and of the
  rank-normalized folded draws ``|θ − median θ|`` (which catches chains that differ in scale).
  It needs at least two chains; with one it is NaN, as in ArviZ.

Non-finite draws are refused: ArviZ answers NaN for a NaN draw and rank-based numbers for an
infinite one, neither of which says what went wrong.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError

__all__ = [
    "check_draws",
    "ess_bulk",
    "ess_tail",
    "ess_mean",
    "rhat_rank",
    "mcse_mean",
    "mcse_sd",
    "convergence_columns",
    "MIN_DRAWS",
]

#: The estimators need at least this many draws per chain (two per split half).
MIN_DRAWS = 4
#: Tail ESS is taken at these quantiles (ArviZ's and Stan's default).
TAIL_PROBABILITIES = (0.05, 0.95)
# A (split) coordinate whose range is below this is constant; np.finfo(float).resolution, as ArviZ.
_CONSTANT = 1e-15


def check_draws(draws: Tensor, name: str = "draws", *, min_draws: int = MIN_DRAWS) -> Tensor:
    """``draws`` as float64 ``(chains, draws, d)``, or a clear refusal.

    Args:
        draws: ``(chains, draws, d)`` MCMC draws.
        name: The argument's name in messages.
        min_draws: The fewest draws per chain accepted (the estimators need `MIN_DRAWS`; a
            [`PosteriorSamples`][torch_mapirl.PosteriorSamples] may hold fewer).

    Returns:
        The draws in float64 (detached).

    Raises:
        ArgumentError: Not a 3-D floating tensor, no chain, draw or coordinate, fewer than
            ``min_draws`` draws per chain, or a NaN or infinite draw (its chain, draw and
            coordinate are named).
    """
    if not isinstance(draws, Tensor) or draws.dim() != 3 or not draws.is_floating_point():
        found = f"a {type(draws).__name__}" if not isinstance(draws, Tensor) else f"shape {tuple(draws.shape)}"
        raise ArgumentError(f"{name} must be a floating (chains, draws, d) tensor; got {found}")
    if 0 in draws.shape:
        raise ArgumentError(f"{name} must hold at least one chain, draw and coordinate; got {tuple(draws.shape)}")
    if draws.shape[1] < min_draws:
        raise ArgumentError(
            f"{name}: the convergence diagnostics need at least {min_draws} draws per chain; got {draws.shape[1]}"
        )
    finite = torch.isfinite(draws)
    if not bool(finite.all()):
        index = [int(i) for i in (~finite).nonzero()[0]]
        raise ArgumentError(f"{name}{index} is {float(draws[tuple(index)])}: posterior draws must be finite")
    return draws.detach().double()


def _split(draws: Tensor) -> Tensor:
    """``(C, n, d)`` → ``(2C, ⌊n/2⌋, d)``: each chain's first and last halves as two chains."""
    half = draws.shape[1] // 2
    return torch.cat([draws[:, :half], draws[:, draws.shape[1] - half :]], dim=0)


def _rank_normalize(draws: Tensor) -> Tensor:
    """Normal scores of the average ranks over all chains and draws, per coordinate (Blom's 3/8)."""
    chains, n, d = draws.shape
    flat = draws.reshape(chains * n, d).T.contiguous()  # (d, S)
    ordered = flat.sort(dim=1).values
    # the average rank of tied values: between (number below) + 1 and (number at or below)
    below = torch.searchsorted(ordered, flat, side="left").double()
    at_or_below = torch.searchsorted(ordered, flat, side="right").double()
    ranks = (below + 1.0 + at_or_below) / 2.0
    size = chains * n
    scores = torch.special.ndtri((ranks - 0.375) / (size + 0.25))
    return scores.T.reshape(chains, n, d)


def _autocovariance(draws: Tensor) -> Tensor:
    """``(C, n, d)`` biased autocovariances at lags ``0 … n−1`` per chain, by FFT (linear memory)."""
    n = draws.shape[1]
    centred = draws - draws.mean(dim=1, keepdim=True)
    size = 1 << (2 * n - 1).bit_length()  # any length ≥ 2n − 1 gives the linear (not circular) sums
    spectrum = torch.fft.rfft(centred, n=size, dim=1)
    return torch.fft.irfft(spectrum * spectrum.conj(), n=size, dim=1)[:, :n] / n


def _ess(draws: Tensor) -> Tensor:
    """Geyer's initial monotone sequence ESS of ``(C, n, d)`` chains (already split), per coordinate."""
    chains, n, d = draws.shape
    total = chains * n
    acov = _autocovariance(draws)
    mean_var = acov[:, 0].mean(dim=0) * n / (n - 1.0)
    var_plus = mean_var * (n - 1.0) / n
    if chains > 1:
        var_plus = var_plus + draws.mean(dim=1).var(dim=0)
    rho = 1.0 - (mean_var - acov.mean(dim=0)) / var_plus  # (n, d)
    rho[0] = 1.0
    pairs = rho[: 2 * (n // 2)].reshape(n // 2, 2, d).sum(dim=1)  # ρ̂_{2k} + ρ̂_{2k+1}
    # The positive sequence runs through the pairs k = 1 … last while every earlier pair is positive;
    # `last` caps it where the pair would reach the final lags (Stan's t < n − 3).
    last = max(0, (n - 3) // 2)
    length = torch.cumprod((pairs[:last] > 0).long(), dim=0).sum(dim=0)  # (d,) pairs 1 … L were reached
    monotone = torch.cummin(pairs, dim=0).values  # each pair capped by the ones before it
    head = torch.where(torch.arange(pairs.shape[0])[:, None] < length, monotone, 0.0).sum(dim=0)
    # the even lag of the pair that ended the sequence still counts when positive (or its pair was kept)
    even = rho.gather(0, (2 * length)[None]).squeeze(0)
    kept = pairs.gather(0, length[None]).squeeze(0) >= 0
    tail = torch.where(length == 0, 1.0, torch.where(kept | (even > 0), even, 0.0))
    tau = torch.clamp(-1.0 + 2.0 * head + tail, min=1.0 / math.log10(total))
    ess = total / tau
    constant = (draws.amax(dim=(0, 1)) - draws.amin(dim=(0, 1))) < _CONSTANT
    return torch.where(constant, torch.full_like(ess, float(total)), ess)


def ess_bulk(draws: Tensor) -> Tensor:
    """Bulk effective sample size: the ESS of the rank-normalized split draws.

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``(d,)``; ``chains · 2⌊n/2⌋`` for a coordinate that never moved.

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    return _ess(_rank_normalize(_split(check_draws(draws))))


def ess_tail(draws: Tensor) -> Tensor:
    """Tail effective sample size: the smaller ESS of the 5% and 95% quantile indicators (split).

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``(d,)``.

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    return _ess_tail(check_draws(draws))


def ess_mean(draws: Tensor) -> Tensor:
    """Effective sample size for the mean: the ESS of the split draws themselves.

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``(d,)``.

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    return _ess(_split(check_draws(draws)))


def rhat_rank(draws: Tensor) -> Tensor:
    """Rank-normalized split R-hat: the larger of the bulk and the folded (tail) split R-hat.

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``(d,)``; ≈ 1 when the chains agree. NaN with one chain (ArviZ's convention: R-hat compares
        chains) and for a coordinate that never moved.

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    draws = check_draws(draws)
    split = _split(draws)
    return _rhat(draws.shape[0], split, _rank_normalize(split))


def mcse_mean(draws: Tensor) -> Tensor:
    """Monte Carlo standard error of the posterior mean: ``sd / √ESS_mean``.

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``(d,)``; 0 for a coordinate that never moved.

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    draws = check_draws(draws)
    return _mcse_mean(draws, _ess(_split(draws)))


def mcse_sd(draws: Tensor) -> Tensor:
    """Monte Carlo standard error of the posterior standard deviation (the delta method on the variance).

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        ``(d,)``; NaN for a coordinate that never moved (as ArviZ).

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    draws = check_draws(draws)
    return _mcse_sd(draws, _ess(_split(draws)))


def convergence_columns(draws: Tensor) -> dict[str, Tensor]:
    """``mcse_mean``, ``mcse_sd``, ``ess_bulk``, ``ess_tail`` and ``r_hat`` of the draws, in one pass.

    The same numbers as the functions of those names, with the draws checked, split and
    rank-normalized once (bulk ESS and R-hat share the normalized draws, both MCSEs the mean ESS).

    Args:
        draws: ``(chains, draws, d)``, at least 4 draws per chain, finite.

    Returns:
        The five ``(d,)`` columns.

    Raises:
        ArgumentError: As [`check_draws`][].
    """
    draws = check_draws(draws)
    split = _split(draws)
    normalized = _rank_normalize(split)
    mean_ess = _ess(split)
    return {
        "mcse_mean": _mcse_mean(draws, mean_ess),
        "mcse_sd": _mcse_sd(draws, mean_ess),
        "ess_bulk": _ess(normalized),
        "ess_tail": _ess_tail(draws),
        "r_hat": _rhat(draws.shape[0], split, normalized),
    }


def _ess_tail(draws: Tensor) -> Tensor:
    """Tail ESS of checked draws."""
    flat = draws.reshape(-1, draws.shape[-1])
    quantiles = torch.quantile(flat, torch.tensor(TAIL_PROBABILITIES, dtype=flat.dtype), dim=0)
    return torch.minimum(*(_ess(_split((draws <= quantile).double())) for quantile in quantiles))


def _split_rhat(draws: Tensor) -> Tensor:
    """Gelman–Rubin's potential scale reduction of ``(C, n, d)`` chains (already split)."""
    n = draws.shape[1]
    between = n * draws.mean(dim=1).var(dim=0)
    within = draws.var(dim=1).mean(dim=0)
    return torch.sqrt((between / within + n - 1.0) / n)


def _median(flat: Tensor) -> Tensor:
    """``(d,)`` medians of ``(S, d)``, the midpoint of the middle pair as NumPy takes it.

    The two middle draws fold to the same distance from it; another rounding of the midpoint
    would break that tie and change the folded ranks.
    """
    ordered = flat.sort(dim=0).values
    middle = flat.shape[0] // 2
    return ordered[middle] if flat.shape[0] % 2 else (ordered[middle - 1] + ordered[middle]) / 2.0


def _rhat(chains: int, split: Tensor, normalized: Tensor) -> Tensor:
    """R-hat of ``chains`` chains from their split draws and those draws rank-normalized."""
    if chains < 2:
        return torch.full((split.shape[-1],), math.nan, dtype=split.dtype)
    bulk = _split_rhat(normalized)
    folded = (split - _median(split.reshape(-1, split.shape[-1]))).abs()
    tail = _split_rhat(_rank_normalize(folded))
    # ArviZ takes max(bulk, tail) in Python: a NaN tail (folded draws all equal) leaves the bulk,
    # and torch.maximum keeps a NaN bulk
    return torch.where(torch.isnan(tail), bulk, torch.maximum(bulk, tail))


def _mcse_mean(draws: Tensor, mean_ess: Tensor) -> Tensor:
    return draws.reshape(-1, draws.shape[-1]).std(dim=0) / mean_ess.sqrt()


def _mcse_sd(draws: Tensor, mean_ess: Tensor) -> Tensor:
    flat = draws.reshape(-1, draws.shape[-1])
    squared = (flat - flat.mean(dim=0)) ** 2
    variance = squared.mean(dim=0)
    variance_of_variance = ((squared**2).mean(dim=0) - variance**2) / mean_ess
    return torch.sqrt(variance_of_variance / variance / 4.0)
