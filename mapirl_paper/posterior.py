r"""Posterior studies: NUTS and Laplace against quadrature, a ValueWalk-style benchmark, Table 2's BIRL rows.

* [`chain_study`][] — Figure 1's chain (β = 1.1, Gaussian and uniform priors): the NUTS
  posterior mean and covariance against lattice quadrature, and the Laplace approximation.
* [`valuewalk_study`][] — the setting of ValueWalk (Bajgar et al., UAI 2024) as closely as our
  domains allow: a 12×12 gridworld, a tabular state reward (144 parameters), γ = 0.9, β = 1, a
  N(0, 10²) prior, 50 demonstrated state-action pairs; NUTS and our PolicyWalk on the same
  posterior in the same run, judged by the same diagnostics.
* [`fit_nuts_cell`][] — one Table 2 training set with BIRL's posterior sampled by NUTS, or by
  the kernel its settings name (elliptical slices for BIRL-U at β = 100; a worker of
  [`torch_mapirl.studies`][]).
"""

from __future__ import annotations

import os
import time

import torch

from mapirl_paper.chain import DEFAULT_BETA, chain_figure
from mapirl_paper.problems import build_posterior, make_problem
from mapirl_paper.table2 import HYPERPARAMETERS
from torch_mapirl import LogPosterior, TabularReward, metrics
from torch_mapirl.baselines import PolicyWalk
from torch_mapirl.data import Demonstrations
from torch_mapirl.envs import gridworld_mdp, sample_gridworld_weights
from torch_mapirl.errors import NotPositiveDefiniteError
from torch_mapirl.fitting import fit_map
from torch_mapirl.inference import (
    HMC,
    NUTS,
    EllipticalSlice,
    PosteriorSamples,
    laplace,
    parameter_space,
    sample_posterior,
    whitened_potential,
)
from torch_mapirl.likelihoods import BoltzmannLikelihood
from torch_mapirl.mdp import policy_iteration
from torch_mapirl.priors import GaussianPrior

__all__ = [
    "chain_study",
    "valuewalk_posterior",
    "valuewalk_study",
    "fit_nuts_cell",
    "NUTS_SETTINGS",
    "UNIFORM_SETTINGS",
    "KERNEL_NAMES",
    "prior_settings",
    "sampler_options",
]

#: Table 2 with NUTS: 4 chains, warm-up and draws per chain (the issue's R-hat ≤ 1.05 check
#: needs several chains; the draws are few because each Table 2 iteration costs ~0.1–1 s).
NUTS_SETTINGS = {"num_chains": 4, "warmup_steps": 150, "num_samples": 150}
#: BIRL-U's sampler unless a kernel is named: at β = 100 NUTS's step collapses under the box
#: (0.45 → 0.0047 in 30 warm-up iterations at 24²/36), and elliptical slices with one block per
#: coordinate mixed best per evaluation there (docs/results.md). ``blocks`` is set to d per cell.
UNIFORM_SETTINGS = {"kernel": "elliptical", "thinning": 4, "warmup_steps": 200, "num_samples": 400}
#: How a Table 2 row names the sampler its settings chose.
KERNEL_NAMES = {"nuts": "NUTS", "hmc": "HMC", "elliptical": "elliptical slices"}


def _moments(draws: torch.Tensor) -> tuple[list[float], list[list[float]]]:
    flat = draws.reshape(-1, draws.shape[-1])
    return flat.mean(0).tolist(), torch.cov(flat.T).reshape(flat.shape[-1], -1).tolist()


def chain_study(
    *,
    num_samples: int = 1000,
    warmup_steps: int = 500,
    num_chains: int = 4,
    seed: int = 0,
    draws_dir: str | None = None,
) -> dict:
    """NUTS and Laplace against lattice quadrature on Figure 1's chain, for both priors.

    Args:
        num_samples: Draws per chain after warm-up.
        warmup_steps: Warm-up iterations per chain.
        num_chains: Chains per prior.
        seed: Seeds the sampler and the Laplace Monte Carlo.
        draws_dir: Folder for each prior's [`PosteriorSamples`][] (``chain_<prior>.pt``), kept so
            that a later estimator can be applied to the same draws (optional).

    Returns:
        ``{prior: {"quadrature": …, "nuts": …, "laplace": …}}`` with means, covariances and the
        sampler's diagnostics.
    """
    out = {}
    for prior in ("gaussian", "uniform"):
        figure = chain_figure(prior, points=201)
        probability, grid = figure.log_posterior.exp(), figure.grid
        r1, r5 = torch.meshgrid(grid, grid, indexing="ij")
        mean = torch.stack([(probability * r1).sum(), (probability * r5).sum()])
        centred = torch.stack([r1 - mean[0], r5 - mean[1]])
        covariance = torch.einsum("ixy,jxy,xy->ij", centred, centred, probability)
        posterior = build_posterior(make_problem("chain"), "boltzmann", prior, beta=DEFAULT_BETA)
        samples = sample_posterior(
            posterior,
            num_samples,
            warmup_steps=warmup_steps,
            num_chains=num_chains,
            generator=torch.Generator().manual_seed(seed),
            warn=False,  # the study reports R-hat and ESS itself
        )
        if draws_dir is not None:
            samples.save(os.path.join(draws_dir, f"chain_{prior}.pt"))
        nuts_mean, nuts_covariance = _moments(samples.samples)
        out[prior] = {
            "quadrature": {"mean": mean.tolist(), "covariance": covariance.tolist()},
            "nuts": {"mean": nuts_mean, "covariance": nuts_covariance, **samples.overview()},
            "laplace": _laplace_record(posterior),
            "laplace_unconstrained": _unconstrained_laplace(posterior, seed),
        }
    return out


def _unconstrained_laplace(posterior: LogPosterior, seed: int, draws: int = 20_000) -> dict:
    """Moments of the ``u``-space Laplace approximation mapped back to θ (by Monte Carlo)."""
    space = parameter_space(posterior)
    potential = whitened_potential(posterior, space, posterior.theta().detach())
    z = torch.randn(draws, space.dimension, generator=torch.Generator().manual_seed(seed), dtype=space.dtype)
    with torch.no_grad():
        theta = potential.theta_of_u(potential.u_of_z(z))
    mean, covariance = _moments(theta)
    return {"mean": mean, "covariance": covariance, "u_mode": potential.center.tolist()}


def _laplace_record(posterior: LogPosterior) -> dict:
    result = fit_map(posterior)
    try:
        approximation = laplace(posterior, result)
    except NotPositiveDefiniteError as error:
        return {"map": result.weight.tolist(), "error": str(error)}
    return {
        "map": result.weight.tolist(),
        "free": approximation.free.tolist(),
        "covariance": approximation.covariance.tolist(),
    }


def valuewalk_posterior(seed: int = 0, *, box: float = 50.0) -> tuple[LogPosterior, torch.Tensor]:
    """ValueWalk's gridworld setting on our 12×12 gridworld; returns the posterior and the expert policy.

    The expert is optimal for a block reward (3×3-cell blocks, weights from the paper's truncated
    Gaussian); its 50 state-action pairs are 5 trajectories of 10 steps. The reward model is
    tabular over the 144 states, the prior N(0, 10²) on each, truncated to ``±box`` (5σ: it
    changes the density by under 1e-6 and gives PolicyWalk the lattice it needs).
    """
    mdp = gridworld_mdp(12, 3, discount=0.9)
    generator = torch.Generator().manual_seed(seed)
    weight = sample_gridworld_weights(mdp.num_features, generator)
    policy = policy_iteration(mdp, mdp.linear_reward(weight)).policy
    demos = Demonstrations.sample(mdp, policy, num_trajectories=5, horizon=10, generator=generator)
    prior = GaussianPrior(loc=0.0, scale=10.0, low=-box, high=box)
    model = TabularReward(mdp.num_states)
    return LogPosterior(model, prior, BoltzmannLikelihood(mdp, demos, beta=1.0)), policy


def valuewalk_study(
    out_dir: str,
    *,
    seed: int = 0,
    num_samples: int = 1000,
    warmup_steps: int = 500,
    num_chains: int = 2,
    walk_steps: int = 100_000,
) -> dict:
    """NUTS and PolicyWalk on ValueWalk's setting, in one run: seconds per effective sample.

    Each sampler's draws are saved under ``out_dir`` as soon as it finishes
    (``valuewalk_nuts.pt``, ``valuewalk_policy_walk.pt``) and reused by a rerun.

    Returns:
        ``{"nuts": summary, "policy_walk": summary, "ratio_seconds_per_effective_sample": …}``,
        the ratio being PolicyWalk's seconds per (min-over-coordinates) effective sample over NUTS's.
    """
    nuts_path = os.path.join(out_dir, "valuewalk_nuts.pt")
    if not os.path.exists(nuts_path):
        posterior, _ = valuewalk_posterior(seed)
        generator = torch.Generator().manual_seed(seed)
        sample_posterior(
            posterior, num_samples, warmup_steps=warmup_steps, num_chains=num_chains, generator=generator, warn=False
        ).save(nuts_path)
    walk_path = os.path.join(out_dir, "valuewalk_policy_walk.pt")
    if not os.path.exists(walk_path):
        posterior, _ = valuewalk_posterior(seed)
        walk = PolicyWalk(posterior, num_samples=walk_steps, burn_in=0.2, generator=1000 * seed + 1)
        walk.run(warn=False).save(walk_path)  # the study reports ESS itself
    nuts, walk = PosteriorSamples.load(nuts_path), PosteriorSamples.load(walk_path)
    out = {"nuts": nuts.overview(), "policy_walk": walk.overview()}
    out["policy_walk"]["step_size"] = float(walk.step_size[0])
    out["policy_walk"]["steps"] = walk_steps
    out["ratio_seconds_per_effective_sample"] = (
        out["policy_walk"]["seconds_per_effective_sample"] / out["nuts"]["seconds_per_effective_sample"]
    )
    return out


def prior_settings(prior: str, features: int, settings: dict | None = None) -> dict | None:
    """The sampler settings of one Table 2 fit: ``settings``, over `UNIFORM_SETTINGS` for BIRL-U.

    A BIRL-U fit whose ``settings`` name no ``kernel`` gets elliptical slices with one block per
    coordinate (``blocks = features``) and `UNIFORM_SETTINGS`'s shape, each overridden by
    ``settings``; naming a kernel (``{"kernel": "nuts"}``) opts out. BIRL-G keeps ``settings``.

    Args:
        prior: ``"gaussian"`` or ``"uniform"``.
        features: d, the cell's number of reward weights.
        settings: The user's overrides (``None`` or empty: none).

    Returns:
        The settings for `fit_nuts_cell` (``None`` when there are none).
    """
    settings = dict(settings or {})
    if prior == "uniform" and "kernel" not in settings:
        settings = {**UNIFORM_SETTINGS, "blocks": features, **settings}
    return settings or None


def fit_nuts_cell(
    prior: str, size: int, block: int, seed: int, settings: dict | None = None, draws_dir: str | None = None
) -> dict:
    """One Table 2 training set: BIRL's posterior by NUTS (or another kernel), its mean scored like every method.

    Args:
        prior: ``"gaussian"`` (BIRL-G) or ``"uniform"`` (BIRL-U).
        size: Gridworld side N.
        block: Feature block side M.
        seed: Training set.
        settings: Overrides of `NUTS_SETTINGS`, and any other `sample_posterior` option (e.g.
            ``{"kernel": "elliptical", "blocks": 36, "thinning": 4}``); the row is named after
            the kernel (``BIRL-U (elliptical slices)``).
        draws_dir: Folder for the [`PosteriorSamples`][], saved as ``seed<k>.pt`` (optional).

    Returns:
        The record of [`fit_cell`][mapirl_paper.table2_study.fit_cell] plus ``ess_min``,
        ``rhat_max``, the sampler's summary, and the MAP's metrics on the same set.
    """
    settings = {**NUTS_SETTINGS, **(settings or {})}
    problem = make_problem("gridworld", size=size, block=block, seed=seed)
    posterior = build_posterior(problem, "boltzmann", prior, beta=HYPERPARAMETERS["boltzmann_beta"])
    start = time.perf_counter()
    result = fit_map(posterior, max_steps=HYPERPARAMETERS["map_steps"])
    map_seconds = time.perf_counter() - start
    samples = sample_posterior(
        posterior,
        settings["num_samples"],
        generator=torch.Generator().manual_seed(seed),
        warn=False,  # the table records R-hat and ESS per fit
        **sampler_options(settings),
    )
    if draws_dir is not None:
        samples.save(os.path.join(draws_dir, f"seed{seed}.pt"))
    summary = samples.overview()
    record = {
        "method": f"BIRL-{prior[0].upper()} ({KERNEL_NAMES[settings.get('kernel', 'nuts')]})",
        "grid": f"{size}x{size}",
        "features": problem.mdp.num_features,
        "seed": seed,
        **_scores(problem, samples.mean),
        "seconds": summary["seconds"] + map_seconds,
        "ess_min": summary["ess_min"],
        "rhat_max": summary.get("rhat_max"),
        "sampler": summary,
        "settings": settings,
        "map": _scores(problem, result.weight),
        "weight": samples.mean.tolist(),
        "std": samples.std.tolist(),
        "true_weight": problem.true_weight.tolist(),
    }
    return record


#: The kernel objects the settings' ``kernel`` names; the other keys that are no run option
#: (``num_chains``, ``warmup_steps``, ``processes``, ``progress``) are the kernel's settings.
KERNELS = {"nuts": NUTS, "hmc": HMC, "elliptical": EllipticalSlice}
_RUN_OPTIONS = ("num_chains", "warmup_steps", "processes", "progress")


def sampler_options(settings: dict) -> dict:
    """`sample_posterior`'s keywords from a fit's flat, JSON-recorded settings.

    ``{"kernel": "elliptical", "blocks": 36, "thinning": 4, "warmup_steps": 200, ...}`` becomes
    ``{"kernel": EllipticalSlice(blocks=36, thinning=4), "warmup_steps": 200, ...}``; without a
    ``kernel`` the settings' kernel options go to ``NUTS``.
    """
    run = {k: v for k, v in settings.items() if k in _RUN_OPTIONS}
    options = {k: v for k, v in settings.items() if k not in (*_RUN_OPTIONS, "num_samples", "kernel")}
    return run | {"kernel": KERNELS[settings.get("kernel", "nuts")](**options)}


def _scores(problem, weight: torch.Tensor) -> dict:
    learned = problem.mdp.linear_reward(weight)
    return {
        "reward_error": metrics.reward_error(problem.true_weight, weight),
        "value_loss": metrics.value_loss(problem.mdp, problem.true_reward, learned),
        "policy_disagreement": metrics.policy_disagreement(problem.mdp, problem.true_reward, learned),
    }
