r"""Posterior draws and their diagnostics, one type for every sampler (NUTS, HMC, PolicyWalk).

Effective sample sizes and split R-hat come from `pyro.ops.stats` (the Gelman et al.
estimators that Stan and ArviZ report). ``action_probabilities`` turns reward draws into what
an IRL user asks of a posterior: per state, how probable it is that each action is optimal.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl._atomic import atomic_torch_save
from torch_mapirl._optional import require
from torch_mapirl._reading import read_torch_file, require_entries, with_checksum
from torch_mapirl.errors import ArgumentError, SamplerWarning
from torch_mapirl.inference._sample_files import check_loaded_samples
from torch_mapirl.mdp import TabularMDP, near_best
from torch_mapirl.qstar import CacheInfo, OptimalQ

__all__ = ["PosteriorSamples"]

_FORMAT = "torch_mapirl.PosteriorSamples"
_VERSION = 2  # 2: with a content checksum
_ENTRIES = {
    "samples": Tensor,
    "kernel": str,
    "acceptance": Tensor,
    "divergences": Tensor,
    "step_size": Tensor,
    "elapsed": (int, float),
    "potential_calls": int,
    "cache": (dict, type(None)),
    "warmup_steps": int,
    "seed": (int, type(None)),
    "extra": dict,
}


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

    def ess(self) -> Tensor:
        """``(d,)`` effective sample size of each coordinate over all chains.

        Pyro's estimator (Geyer's initial monotone sequence on the Stan autocorrelation), whose
        running minimum is taken with `torch.cummin`: Pyro's own builds an ``N × N``
        mask, which needs terabytes for a 10⁵-step PolicyWalk chain. Equal to
        `pyro.ops.stats.effective_sample_size` to rounding (tested).

        A coordinate that never moved has no autocorrelation to estimate: its ESS is NaN, and
        [`problems`][] (and so the sampler's ``SamplerWarning``) names it.

        Raises:
            ArgumentError: Fewer than 4 draws per chain (the estimator's pairs need them; on 2
                draws it returned −2).
        """
        if self.num_draws < 4:
            raise ArgumentError(f"the effective sample size needs at least 4 draws per chain; got {self.num_draws}")
        return effective_sample_size(self.samples.double())

    def rhat(self) -> Tensor:
        """``(d,)`` split R-hat of each coordinate (Pyro's ``split_gelman_rubin``); ≈ 1 when mixed."""
        split_gelman_rubin = require("pyro.ops.stats", "mcmc", "R-hat").split_gelman_rubin

        if self.num_draws < 4:
            raise ArgumentError(f"split R-hat needs at least 4 draws per chain; got {self.num_draws}")
        return split_gelman_rubin(self.samples.double(), chain_dim=0, sample_dim=1)

    def seconds_per_effective_sample(self) -> float:
        """``elapsed / min(ESS)``: the cost of one effective sample of the worst-mixing coordinate."""
        return self.elapsed / float(self.ess().min())

    def summary(self) -> dict:
        """Scalar diagnostics: ESS and R-hat extremes, acceptance, divergences, cost."""
        ess = self.ess()
        out = {
            "kernel": self.kernel,
            "chains": self.num_chains,
            "draws": self.num_draws,
            "ess_min": float(ess.min()),
            "ess_median": float(ess.median()),
            "acceptance": float(self.acceptance.mean()),
            "divergences": int(self.divergences.sum()),
            "seconds": self.elapsed,
            "seconds_per_effective_sample": self.elapsed / float(ess.min()),
            "potential_calls": self.potential_calls,
        }
        if self.num_chains > 1 and self.num_draws >= 4:
            rhat = self.rhat()
            out["rhat_max"] = float(rhat.max())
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

    def summary_table(self, names: list[str] | None = None) -> str:
        """Per-coordinate mean, sd, 5%/50%/95%, bulk and tail ESS and R-hat, as Pyro prints it.

        Args:
            names: Row names (``θ[i]`` by default).

        Returns:
            The table, one row per coordinate.
        """
        from torch_mapirl.inference._diagnostics import summary_table

        return summary_table(self.samples, names)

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
        payload = {
            "format": _FORMAT,
            "version": _VERSION,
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
        atomic_torch_save(with_checksum(payload), path)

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
        payload = read_torch_file(path, "PosteriorSamples", _FORMAT, (1, _VERSION), checksummed_from=2)
        require_entries(payload, _ENTRIES, path, "PosteriorSamples")
        check_loaded_samples(payload, os.fspath(path))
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


def effective_sample_size(draws: Tensor) -> Tensor:
    """ESS of ``(chains, draws, d)`` per coordinate, in linear memory (see [`PosteriorSamples.ess`][]).

    Args:
        draws: ``(C, N, d)`` with ``N ≥ 2``.

    Returns:
        ``(d,)`` effective sample sizes.
    """
    autocovariance = require("pyro.ops.stats", "mcmc", "the effective sample size").autocovariance

    chains, n = draws.shape[0], draws.shape[1]
    series = draws.transpose(0, 1)  # (N, C, d)
    gamma = autocovariance(series, dim=0)  # (N, C, d)
    chain_var = series.var(dim=0)
    var_within = chain_var.mean(dim=0)
    var_estimator = (n - 1) / n * var_within
    if chains > 1:
        var_estimator = var_estimator + series.mean(dim=0).var(dim=0)
    else:
        var_within = var_estimator
    rho = (var_estimator - var_within + gamma.mean(dim=1)) / var_estimator
    rho[0] = 1
    rho = rho if n % 2 == 0 else rho[:-1]
    pairs = rho.reshape(n // 2, 2, *rho.shape[1:]).sum(dim=1)
    tau = -1 + 2 * pairs[0]
    if pairs.shape[0] > 1:
        tau = tau + 2 * torch.cummin(pairs[1:].clamp(min=0), dim=0).values.sum(dim=0)
    return chains * n / tau
