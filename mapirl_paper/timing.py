r"""Figure 2 and the caching claim (docs/math.md, Timing of Figure 2): error against CPU time, and cache speed-ups.

* [`map_trace`][] — a MAP-B fit's ‖w*−w^L‖₂ and V*−V^L against the seconds since its start;
* [`birl_trace`][] — the same for PolicyWalk's running posterior mean (20% burn-in of the
  chain so far), so that both curves answer "what would I have if I stopped now?";
* [`cache_timing`][] — one MAP-B fit to convergence in each solve mode (cold policy
  iteration, warm-started policy iteration, the region cache), for the 1.5–4.2× claim.

Metrics are computed after the fits from the recorded iterates, so they never count as fit time.
"""

from __future__ import annotations

import math
import time

import torch

from mapirl_paper.problems import Problem, build_posterior, make_problem
from torch_mapirl import metrics
from torch_mapirl.baselines import PolicyWalk
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting import StepInfo, fit_map
from torch_mapirl.mdp import policy_iteration

__all__ = ["map_trace", "birl_trace", "cache_timing", "trace_task", "CACHE_MODES_TIMED", "warm_up"]

CACHE_MODES_TIMED = ("cold", "warm", "cached")


def _checkpoints(count: int, points: int) -> list[int]:
    """About ``points`` indices in ``[0, count)``, log-spaced so that early progress shows."""
    if count <= points:
        return list(range(count))
    spaced = {int(round(math.exp(x * math.log(count) / (points - 1)))) - 1 for x in range(points)}
    return sorted({min(max(i, 0), count - 1) for i in spaced} | {count - 1})


def _curve(problem: Problem, times: list[float], weights: list[torch.Tensor]) -> dict:
    true_value = float(problem.mdp.initial @ policy_iteration(problem.mdp, problem.true_reward).values)
    errors, losses = [], []
    for weight in weights:
        errors.append(metrics.reward_error(problem.true_weight, weight))
        losses.append(
            metrics.value_loss(
                problem.mdp, problem.true_reward, problem.mdp.linear_reward(weight), true_value=true_value
            )
        )
    return {"seconds": times, "reward_error": errors, "value_loss": losses}


def map_trace(
    problem: Problem, *, prior: str = "gaussian", beta: float = 100.0, max_steps: int = 1000, points: int = 40
) -> dict:
    """MAP-B's error curve: iterates recorded at every step, metrics at ~``points`` of them."""
    posterior = build_posterior(problem, "boltzmann", prior, beta=beta)
    recorded: list[tuple[float, torch.Tensor]] = []

    def record(info: StepInfo) -> None:
        recorded.append((info.elapsed, info.posterior.theta().detach().clone()))

    result = fit_map(posterior, max_steps=max_steps, callback=record)
    picks = _checkpoints(len(recorded), points)
    curve = _curve(problem, [recorded[i][0] for i in picks], [recorded[i][1] for i in picks])
    return {**curve, "total_seconds": result.runtime, "steps": result.steps, "status": result.status.value}


def birl_trace(
    problem: Problem,
    *,
    prior: str = "gaussian",
    beta: float = 100.0,
    samples: int = 10_000,
    burn_in: float = 0.2,
    step_size: float = 0.05,
    points: int = 40,
) -> dict:
    """PolicyWalk's error curve: the running posterior mean at ~``points`` chain lengths."""
    posterior = build_posterior(problem, "boltzmann", prior, beta=beta)
    walk = PolicyWalk(
        posterior,
        step_size=step_size,
        num_samples=samples,
        burn_in=burn_in,
        generator=problem.generator,
        initial=posterior.theta().detach(),
    )
    result = walk.run(warn=False)  # the study reports ESS itself
    picks = _checkpoints(samples, points)
    means = [result.trace[int(burn_in * (k + 1)) : k + 1].mean(0) for k in picks]
    curve = _curve(problem, [float(result.sample_times[k]) for k in picks], means)
    return {**curve, "total_seconds": result.runtime, "steps": samples, "acceptance_rate": result.acceptance_rate}


def warm_up() -> None:
    """Run one short fit per solve mode so that first-call costs are not timed.

    torch.optim's first step imports torch._dynamo (~1 s), which would otherwise be charged to
    whichever configuration runs first.
    """
    for mode in CACHE_MODES_TIMED:
        problem = make_problem("gridworld", size=8, block=4, seed=0)
        fit_map(build_posterior(problem, "boltzmann", "gaussian", beta=100.0, cache=mode), max_steps=3)


def cache_timing(
    size: int, block: int, seed: int, *, beta: float = 100.0, prior: str = "gaussian", max_steps: int = 1000
) -> dict:
    """One MAP-B fit to convergence per solve mode on the same training set.

    All modes give the same values and gradients (tested), so they follow the same path and only
    the time differs. Returns, per mode, seconds, steps, evaluations, MDP solves,
    factorizations, cache hits and the final metrics.
    """
    out = {}
    for mode in CACHE_MODES_TIMED:
        problem = make_problem("gridworld", size=size, block=block, seed=seed)
        posterior = build_posterior(problem, "boltzmann", prior, beta=beta, cache=mode)
        start = time.perf_counter()
        result = fit_map(posterior, max_steps=max_steps)
        seconds = time.perf_counter() - start
        info = result.solver
        learned = posterior.reward_model().detach()
        out[mode] = {
            "seconds": seconds,
            "steps": result.steps,
            "evaluations": info.hits + info.misses,
            "solves": info.solves,
            "factorizations": info.factorizations,
            "hits": info.hits,
            "reward_error": metrics.reward_error(problem.true_weight, result.weight),
            "value_loss": metrics.value_loss(problem.mdp, problem.true_reward, learned),
        }
    return out


def trace_task(
    kind: str, size: int, block: int, seed: int, prior: str = "gaussian", beta: float = 100.0, samples: int = 10_000
) -> dict:
    """A study worker ([`studies`][torch_mapirl.studies]): ``kind`` ∈ {MAP-B, BIRL, cache}."""
    if kind == "cache":
        warm_up()
        modes = cache_timing(size, block, seed, beta=beta, prior=prior)
        return {"kind": kind, "size": size, "block": block, "seed": seed, "modes": modes}
    problem = make_problem("gridworld", size=size, block=block, seed=seed)
    if kind == "MAP-B":
        warm_up()
        trace = map_trace(problem, prior=prior, beta=beta)
    elif kind == "BIRL":
        trace = birl_trace(problem, prior=prior, beta=beta, samples=samples)
    else:
        raise ArgumentError(f"kind must be 'MAP-B', 'BIRL' or 'cache'; got {kind!r}")
    return {"kind": kind, "size": size, "block": block, "seed": seed, "prior": prior, **trace}
