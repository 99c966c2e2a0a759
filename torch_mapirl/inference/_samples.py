r"""Posterior draws and their diagnostics, one type for every sampler (NUTS, HMC, PolicyWalk).

Effective sample sizes, rank-normalized split R-hat and Monte Carlo standard errors come from
`torch_mapirl.inference._convergence` (Vehtari et al. 2021's estimators, checked against ArviZ to
1e-8). ``action_probabilities`` turns reward draws into what
an IRL user asks of a posterior: per state, how probable it is that each action is optimal.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl._optional import require
from torch_mapirl.errors import ArgumentError, SamplerWarning
from torch_mapirl.inference._convergence import check_draws, ess_bulk, ess_mean, ess_tail, mcse_mean, rhat_rank
from torch_mapirl.inference._sample_files import read_samples_file, write_samples_file
from torch_mapirl.mdp import TabularMDP, near_best
from torch_mapirl.qstar import CacheInfo, OptimalQ

__all__ = ["PosteriorSamples", "DIAGNOSTICS"]

#: The estimators behind every ESS, R-hat and MCSE here, named in each record [`overview`][] writes,
#: so that a record made with an earlier estimator is told apart from one made with these.
DIAGNOSTICS = "rank-normalized split (Vehtari et al. 2021, as ArviZ)"


@dataclass
class PosteriorSamples:
    """Draws ``θ ∼ P(θ | X)`` from one or more chains, with the sampler's own statistics.

    Attributes:
        samples: ``(chains, draws, d)`` draws after warm-up, in θ-space (inside the prior's box).
        kernel: The sampler's name (``"nuts"``, ``"hmc"``, ``"elliptical"``, ``"policy_walk"``).
        acceptance: ``(chains,)`` mean acceptance probability (or rate) per chain.
        divergences: ``(chains,)`` divergent transitions per chain (0 for samplers without).
        step_size: ``(chains,)`` adapted step size per chain (NaN where it has none).
        elapsed: Seconds of sampling, warm-up included, summed over chains.
        potential_calls: Log-posterior-and-gradient evaluations over all chains.
        cache: Region-cache counters summed over chains (``None`` without ``Q*``).
        warmup_steps: Warm-up (or burn-in) iterations per chain, not in ``samples``.
        seed: The seed each chain's randomness was derived from (``None`` if not seeded so).
    """

    samples: Tensor
    kernel: str
    acceptance: Tensor
    divergences: Tensor
    step_size: Tensor
    elapsed: float
    potential_calls: int = 0
    cache: CacheInfo | None = None
    warmup_steps: int = 0
    seed: int | None = None
    extra: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ summaries
    @property
    def num_chains(self) -> int:
        """Number of chains."""
        return self.samples.shape[0]

    @property
    def num_draws(self) -> int:
        """Draws per chain."""
        return self.samples.shape[1]

    @property
    def mean(self) -> Tensor:
        """``(d,)`` posterior mean over every chain's draws."""
        return self.samples.reshape(-1, self.samples.shape[-1]).mean(0)

    @property
    def std(self) -> Tensor:
        """``(d,)`` posterior standard deviation over every chain's draws."""
        return self.samples.reshape(-1, self.samples.shape[-1]).std(0)

    def __post_init__(self) -> None:
        check_draws(self.samples, "samples", min_draws=1)  # the estimators refuse fewer than 4 themselves

    def ess(self, method: str = "bulk") -> Tensor:
        """``(d,)`` effective sample size of each coordinate over all chains.

        Vehtari et al. (2021)'s estimators, as Stan and ArviZ compute them (checked against ArviZ
        to 1e-8): never negative, at most ``S log₁₀ S`` for ``S`` draws; a coordinate that never
        moved has ESS ``S`` (and [`problems`][] names it).

        Args:
            method: ``"bulk"`` (rank-normalized split draws: for means and medians, the default),
                ``"tail"`` (the 5% and 95% quantiles) or ``"mean"`` (the split draws themselves:
                the one behind [`mcse`][]).

        Raises:
            ArgumentError: An unknown ``method``, or fewer than 4 draws per chain.
        """
        estimators = {"bulk": ess_bulk, "tail": ess_tail, "mean": ess_mean}
        if method not in estimators:
            raise ArgumentError(f"method must be one of {sorted(estimators)}; got {method!r}")
        return estimators[method](self.samples)

    def rhat(self) -> Tensor:
        """``(d,)`` rank-normalized split R-hat of each coordinate; ≈ 1 when mixed, NaN with one chain.

        Raises:
            ArgumentError: Fewer than 4 draws per chain.
        """
        return rhat_rank(self.samples)

    def mcse(self) -> Tensor:
        """``(d,)`` Monte Carlo standard error of the posterior mean, ``sd / √ESS_mean``.

        Raises:
            ArgumentError: Fewer than 4 draws per chain.
        """
        return mcse_mean(self.samples)

    def seconds_per_effective_sample(self) -> float:
        """``elapsed / min(bulk ESS)``: the cost of one effective sample of the worst-mixing coordinate."""
        return self.elapsed / float(self.ess().min())

    def summary(self) -> dict[str, Tensor]:
        """Per coordinate, what ArviZ's ``summary`` reports: the table [`summary_table`][] prints.

        Returns:
            ``{"mean", "sd", "5%", "50%", "95%", "mcse_mean", "mcse_sd", "ess_bulk", "ess_tail",
            "r_hat"}``, each ``(d,)`` (``r_hat`` NaN with one chain).

        Raises:
            ArgumentError: Fewer than 4 draws per chain.
        """
        from torch_mapirl.inference._diagnostics import coordinate_summary

        return coordinate_summary(self.samples)

    def summary_table(self, names: list[str] | None = None) -> str:
        """[`summary`][] as a fixed-width table, one row per coordinate.

        Args:
            names: Row names (``θ[i]`` by default).

        Returns:
            The table.

        Raises:
            ArgumentError: ``names`` does not name every coordinate, or fewer than 4 draws per chain.
        """
        from torch_mapirl.inference._diagnostics import summary_table

        return summary_table(self.summary(), names)

    def overview(self) -> dict:
        """The run in scalars: [`summary`][]'s extremes beside the sampler's own statistics.

        Returns:
            ``kernel``, ``chains``, ``draws``; ``ess_min``, ``ess_median`` (bulk ESS),
            ``ess_tail_min``, ``mcse_max`` (of the mean); ``rhat_max`` and
            ``rhat_fraction_below_1.05`` (with two chains or more); ``acceptance``,
            ``divergences``, ``seconds``, ``seconds_per_effective_sample`` (over the worst bulk
            ESS), ``potential_calls``, ``cache_hit_rate`` (with ``Q*``); ``diagnostics``, the
            estimators' name (records written before them lack it).

        Raises:
            ArgumentError: Fewer than 4 draws per chain.
        """
        columns = self.summary()
        ess = columns["ess_bulk"]
        out = {
            "kernel": self.kernel,
            "chains": self.num_chains,
            "draws": self.num_draws,
            "ess_min": float(ess.min()),
            "ess_median": float(ess.quantile(0.5)),  # torch.median takes the lower of the middle pair
            "ess_tail_min": float(columns["ess_tail"].min()),
            "mcse_max": float(columns["mcse_mean"].max()),
            "acceptance": float(self.acceptance.mean()),
            "divergences": int(self.divergences.sum()),
            "seconds": self.elapsed,
            "seconds_per_effective_sample": self.elapsed / float(ess.min()),
            "potential_calls": self.potential_calls,
            "diagnostics": DIAGNOSTICS,
        }
        if self.num_chains > 1:
            rhat = columns["r_hat"]
            finite = rhat[~torch.isnan(rhat)]  # NaN only where a coordinate never moved
            out["rhat_max"] = float(finite.max()) if finite.numel() else math.nan
            out["rhat_fraction_below_1.05"] = float((rhat <= 1.05).double().mean())
        if self.cache is not None:
            out["cache_hit_rate"] = self.cache.hit_rate
        return out

    def problems(self) -> list[str]:
        """What makes these draws unreliable, in words.

        The checks are `sampler_problems`'s.

        Returns:
            One sentence per problem: R-hat, ESS, divergences, a collapsed step size, trees at
            the depth cap, coordinates that never moved. Empty when none is seen.
        """
        from torch_mapirl.inference._diagnostics import sampler_problems

        depth = self.extra.get("max_tree_depth") if self.kernel == "nuts" else None
        iterations = self.num_chains * (self.warmup_steps + self.num_draws * self.extra.get("thinning", 1))
        leapfrog = self.potential_calls / iterations if depth is not None and iterations else None
        return sampler_problems(
            self.samples,
            divergences=int(self.divergences.sum()),
            step_size=self.step_size if self.kernel in ("nuts", "hmc") else None,  # adapted ones only
            leapfrog_per_iteration=leapfrog,
            max_tree_depth=depth,
            slice_evaluations=self._slice_evaluations(),
        )

    def _slice_evaluations(self) -> float | None:
        """Mean log-density evaluations per elliptical slice update (``None`` for other kernels).

        An iteration updates ``extra["blocks"]`` blocks, one slice each (1 in draws saved
        before blocks existed).
        """
        per_chain = self.extra.get("evaluations_per_iteration") if self.kernel == "elliptical" else None
        return sum(per_chain) / len(per_chain) / self.extra.get("blocks", 1) if per_chain else None

    def warn_if_unreliable(self, who: str, stacklevel: int = 3) -> None:
        """Raise a [`SamplerWarning`][torch_mapirl.errors.SamplerWarning] listing [`problems`][], if any.

        Args:
            who: The sampler's name for the message.
            stacklevel: Passed to `warnings.warn` (the sampler's caller by default).
        """
        problems = self.problems()
        if problems:
            warnings.warn(
                f"{who}: these draws are not reliable yet — " + "; ".join(problems),
                SamplerWarning,
                stacklevel=stacklevel,
            )

    def to_arviz(self, names: list[str] | None = None):
        """The draws as ArviZ data (``pip install torch_mapirl[arviz]``), for ArviZ's plots and stats.

        Args:
            names: Names of the ``d`` coordinates (``0 … d−1`` by default).

        Returns:
            (xarray.DataTree): ArviZ's data, with group ``posterior`` holding ``theta`` over
                ``(chain, draw, coordinate)`` (the kernel, warm-up and divergences as its
                attributes) and group ``sample_stats`` each chain's step size and acceptance.

        Raises:
            ImportError: ArviZ (``arviz-base``) is not installed; the message says how to.
        """
        arviz_base = require("arviz_base", "arviz", "to_arviz (ArviZ)")
        chains, draws, dimension = self.samples.shape
        names = list(range(dimension)) if names is None else list(names)
        if len(names) != dimension:
            raise ArgumentError(f"names must give {dimension} coordinate names; got {len(names)}")
        per_draw = lambda values: values.double()[:, None].expand(chains, draws).cpu().numpy()  # noqa: E731
        return arviz_base.from_dict(
            {
                "posterior": {"theta": self.samples.detach().double().cpu().numpy()},
                "sample_stats": {"step_size": per_draw(self.step_size), "acceptance": per_draw(self.acceptance)},
            },
            dims={"theta": ["coordinate"]},
            coords={"coordinate": names},
            attrs={
                "posterior": {
                    "kernel": self.kernel,
                    "warmup_steps": self.warmup_steps,
                    "divergences": int(self.divergences.sum()),
                    "sampling_library": "torch_mapirl (Pyro)",
                }
            },
        )

    # ------------------------------------------------------------------ IRL quantities
    def action_probabilities(
        self, mdp: TabularMDP, reward_of: Callable[[Tensor], Tensor] | None = None, *, thin: int = 1
    ) -> Tensor:
        """Per state, the posterior probability that each action is optimal.

        Each kept draw's reward is solved (mostly region-cache hits: neighbouring draws share
        regions) and every near-best action of ``Q*`` counts as optimal, so a state with tied
        actions gives each of them that draw's full weight.

        Args:
            mdp: The MDP.
            reward_of: Maps a draw θ ``(d,)`` to a reward ``(S,)`` or ``(S, A)``; by default
                ``mdp.linear_reward`` when ``d`` is the number of features, else θ itself as a
                tabular reward (``d = S`` or ``S·A``).
            thin: Use every ``thin``-th draw of each chain.

        Returns:
            ``(S, A)`` probabilities in the MDP's dtype.

        Raises:
            ArgumentError: No default ``reward_of`` fits ``d``, or ``thin`` < 1.
        """
        check_int(thin, "thin")
        reward_of = reward_of or _default_reward_of(mdp, self.samples.shape[-1])
        solver = OptimalQ(mdp)
        draws = self.samples[:, ::thin].reshape(-1, self.samples.shape[-1])
        total = torch.zeros(mdp.num_states, mdp.num_actions, dtype=mdp.dtype, device=mdp.device)
        with torch.no_grad():
            for theta in draws:
                total += near_best(solver(reward_of(theta))).to(mdp.dtype)
        return total / draws.shape[0]

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> None:
        """Write the draws and statistics atomically (a temporary file, then a rename).

        Args:
            path: Target file.
        """
        entries = {
            "samples": self.samples,
            "kernel": self.kernel,
            "acceptance": self.acceptance,
            "divergences": self.divergences,
            "step_size": self.step_size,
            "elapsed": self.elapsed,
            "potential_calls": self.potential_calls,
            "cache": None if self.cache is None else vars(self.cache),
            "warmup_steps": self.warmup_steps,
            "seed": self.seed,
            "extra": self.extra,
        }
        write_samples_file(entries, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> PosteriorSamples:
        """Read draws written by [`save`][].

        Args:
            path: The file.

        Returns:
            The [`PosteriorSamples`][].

        Raises:
            FileNotFoundError: The file does not exist.
            FileFormatError: It is empty, damaged, another kind of file, lacks an entry, does not
                match its checksum, or holds a field of the wrong shape or a non-finite draw
                (the field is named).
        """
        payload = read_samples_file(path)
        cache = payload["cache"]
        return cls(
            samples=payload["samples"],
            kernel=payload["kernel"],
            acceptance=payload["acceptance"],
            divergences=payload["divergences"],
            step_size=payload["step_size"],
            elapsed=payload["elapsed"],
            potential_calls=payload["potential_calls"],
            cache=None if cache is None else CacheInfo(**cache),
            warmup_steps=payload["warmup_steps"],
            seed=payload["seed"],
            extra=payload["extra"],
        )


def _default_reward_of(mdp: TabularMDP, dimension: int) -> Callable[[Tensor], Tensor]:
    """θ ↦ reward for linear rewards over the MDP's features or for tabular rewards."""
    S, A = mdp.num_states, mdp.num_actions
    if mdp.features is not None and dimension == mdp.num_features:
        return mdp.linear_reward
    if dimension == S:
        return lambda theta: theta
    if dimension == S * A:
        return lambda theta: theta.reshape(S, A)
    raise ArgumentError(
        f"draws have d = {dimension}, which is neither the MDP's {mdp.num_features} features, "
        f"S = {S} nor S·A = {S * A}; pass reward_of=θ ↦ reward"
    )
