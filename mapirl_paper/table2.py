r"""The Table 2 methods: one function per row, each fitting one training set (docs/math.md, The gridworld of Table 2).

Every method sees the same [`Problem`][mapirl_paper.problems.Problem] (a fresh ``w*``
and 10×50 demonstrations from the set's seed) and returns the learned weight. The
hyperparameters that the paper leaves open are fixed here, once, for all cells
(`HYPERPARAMETERS`; the reasons are in ``docs/results.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from mapirl_paper.problems import Problem, build_posterior, make_prior
from torch_mapirl.baselines import PolicyWalk, mmp, natpm
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting import TensorBoardLogger, fit_map

__all__ = ["METHODS", "HYPERPARAMETERS", "Fit", "fit_method", "method_seconds_hint"]

#: Table 2's rows, in the paper's order.
METHODS = ("NatPM", "PlainPM", "MaxEnt", "MMP", "BIRL-U", "BIRL-G", "MAP-B-U", "MAP-B-G", "MAP-E-G", "MAP-J-G")

#: The open hyperparameters, chosen once for every cell (reasons in docs/results.md).
HYPERPARAMETERS = {
    # β of the Boltzmann likelihood (Eq. 4), shared by MAP-B and BIRL so that both target the
    # same posterior; 100 is the value closest to the paper on both metrics for MAP-B-G (issue 3).
    "boltzmann_beta": 100.0,
    # MaxEnt: f_E is the per-trajectory log-likelihood; β = M = 10 makes β·f_E the likelihood of
    # the whole data set, the Bayesian reading of P(X | R).
    "maxent_beta": 10.0,
    # Policy matching: β scales f_J (a mean squared policy gap in [−2, 0]); β_J is the softmax
    # inverse temperature of J = softmax(β_J Q*).
    "policy_matching_beta": 500.0,
    "policy_beta": 10.0,
    # MAP fits: fit_map's default optimizer (L-BFGS, projected gradient once the box binds),
    # up to 1000 steps (uniform-prior fits need ~350 to converge at 24×24, d = 36).
    "map_steps": 1000,
    # fit_map restarts from prior draws (1: the paper's single fit; issue 11 reruns PlainPM and
    # MAP-J-G with 4 to see whether their poor local optima go)
    "map_restarts": 1,
    # MMP: λ = 1/σ² with the true σ = 0.1, no loss augmentation (Table 1's MMP), α_t = α₀/√t.
    "mmp_lambda": 100.0,
    "mmp_steps": 200,
    "mmp_step_size": 1e-3,
    # NatPM: Armijo steps along the natural gradient, β_J as PlainPM.
    "natpm_steps": 100,
    # PolicyWalk: δ = 0.05 (its default), 10⁴ samples, 20% burn-in, started at a prior
    # draw like the MAP fits.
    "birl_samples": 10_000,
    "birl_burn_in": 0.2,
    "birl_step": 0.05,
}


@dataclass
class Fit:
    """What a method returned for one training set.

    Attributes:
        weight: The learned weight ``w^L``.
        seconds: CPU wall time of the fit (metrics excluded).
        steps: Iterations (MAP steps, subgradient steps, MCMC samples).
        solves: MDP solves, where the method counts them.
        history: The method's objective per step (log posterior, f_J, MMP cost).
        extra: Method-specific numbers (acceptance rate, cache hits, …).
    """

    weight: Tensor
    seconds: float
    steps: int
    solves: int | None = None
    history: list[float] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


def _map(problem: Problem, likelihood: str, prior: str, log_dir: str | None, hp: dict, **options) -> Fit:
    beta = {
        "boltzmann": hp["boltzmann_beta"],
        "maxent": hp["maxent_beta"],
        "policy_matching": hp["policy_matching_beta"],
    }[likelihood]
    if likelihood == "policy_matching":
        options["policy_beta"] = hp["policy_beta"]
    posterior = build_posterior(problem, likelihood, prior, beta=beta, **options)
    callbacks = []
    if log_dir is not None:
        callbacks.append(
            TensorBoardLogger(
                log_dir,
                true_weight=problem.true_weight,
                eval_every=25,
                hparams={"likelihood": likelihood, "prior": prior, "beta": beta},
            )
        )
    restarts = hp["map_restarts"]
    starts = torch.Generator().manual_seed(10_000 + problem.seed) if restarts > 1 else None
    result = fit_map(
        posterior, max_steps=hp["map_steps"], callback=callbacks or None, restarts=restarts, generator=starts
    )
    cache = result.solver
    extra = {} if cache is None else {"cache_hits": cache.hits, "cache_misses": cache.misses}
    return Fit(
        result.weight.detach(),
        result.runtime,
        result.steps,
        None if cache is None else cache.solves,
        result.history,
        {**extra, "status": result.status.value},
    )


def _birl(problem: Problem, prior: str, hp: dict) -> Fit:
    posterior = build_posterior(problem, "boltzmann", prior, beta=hp["boltzmann_beta"])
    walk = PolicyWalk(
        posterior,
        step_size=hp["birl_step"],
        num_samples=hp["birl_samples"],
        burn_in=hp["birl_burn_in"],
        generator=problem.generator,
        initial=posterior.theta().detach(),
    )
    result = walk.run(warn=False)  # the study reports ESS itself
    solves = None if result.solver is None else result.solver.solves
    return Fit(
        result.mean,
        result.runtime,
        walk.num_samples,
        solves,
        result.log_posterior.tolist(),
        {"acceptance_rate": result.acceptance_rate, "seconds_per_sample": result.runtime / walk.num_samples},
    )


def _natpm(problem: Problem, hp: dict) -> Fit:
    start = make_prior(problem, "uniform").sample((problem.mdp.num_features,), problem.generator)
    result = natpm(
        problem.mdp, problem.demonstrations, policy_beta=hp["policy_beta"], steps=hp["natpm_steps"], initial=start
    )
    return Fit(result.weight, result.runtime, result.steps, None, result.history)


def _mmp(problem: Problem, hp: dict) -> Fit:
    result = mmp(
        problem.mdp, problem.demonstrations, lam=hp["mmp_lambda"], steps=hp["mmp_steps"], step_size=hp["mmp_step_size"]
    )
    return Fit(result.weight, result.runtime, result.steps, result.solves, result.history)


def fit_method(method: str, problem: Problem, *, log_dir: str | None = None, overrides: dict | None = None) -> Fit:
    """Fit one Table 2 row's method to one problem.

    Args:
        method: One of `METHODS`.
        problem: The training set.
        log_dir: TensorBoard directory for MAP fits (baselines are logged by the caller).
        overrides: Replacements for entries of `HYPERPARAMETERS` (e.g. a shorter chain).

    Returns:
        A [`Fit`][].

    Raises:
        ArgumentError: Unknown method or hyperparameter.
    """
    hp = dict(HYPERPARAMETERS)
    unknown = set(overrides or {}) - set(hp)
    if unknown:
        raise ArgumentError(f"overrides has unknown hyperparameters {sorted(unknown)}; known: {sorted(hp)}")
    hp.update(overrides or {})
    started = time.perf_counter()
    if method == "NatPM":
        fit = _natpm(problem, hp)
    elif method == "MMP":
        fit = _mmp(problem, hp)
    elif method in ("BIRL-U", "BIRL-G"):
        fit = _birl(problem, "uniform" if method.endswith("U") else "gaussian", hp)
    elif method in ("PlainPM", "MaxEnt") or method.startswith("MAP-"):
        likelihood, prior = {
            "PlainPM": ("policy_matching", "uniform"),
            "MaxEnt": ("maxent", "uniform"),
            "MAP-B-U": ("boltzmann", "uniform"),
            "MAP-B-G": ("boltzmann", "gaussian"),
            "MAP-E-G": ("maxent", "gaussian"),
            "MAP-J-G": ("policy_matching", "gaussian"),
        }.get(method, (None, None))
        if likelihood is None:
            raise ArgumentError(f"method must be one of {list(METHODS)}; got {method!r}")
        fit = _map(problem, likelihood, prior, log_dir, hp)
    else:
        raise ArgumentError(f"method must be one of {list(METHODS)}; got {method!r}")
    fit.extra.setdefault("total_seconds", time.perf_counter() - started)
    return fit


def method_seconds_hint(method: str, features: int, states: int) -> float:
    """A rough cost model used only to start the longest fits first (load balance)."""
    scale = states / 576
    if method.startswith("BIRL"):
        return 25.0 * scale
    if method == "NatPM":  # a dense d×d metric and d right-hand sides per trial step: ≈50 s at d = 1024
        return (0.5 + (features / 150) ** 2) * scale
    return (1.0 + features / 100) * scale
