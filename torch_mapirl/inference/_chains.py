r"""The one runner of every kernel's chains: here one after another, or in spawned workers.

`run_steps` is the only MCMC loop of the package: warm-up iterations, then ``num_samples ·
thinning`` iterations keeping every ``thinning``-th state, a hook after each (Pyro's
``hook_fn`` signature). Each chain's randomness comes from its own seed, with torch's global
generator forked around it, so a chain's draws are the same whether it runs here or in a
worker process.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from torch import Tensor

from torch_mapirl._parent_watch import init_worker
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.inference._kernels import ChainStatistics, ChainStepper, Kernel
from torch_mapirl.inference._potential import WhitenedPotential, parameter_space
from torch_mapirl.inference._progress_lines import ProgressBar, ProgressLines
from torch_mapirl.qstar import CACHE_COUNTERS, CacheInfo

__all__ = ["Chain", "ChainPlan", "run_steps", "run_chain", "counted_chain", "parallel_chains", "sum_caches"]


@dataclass(frozen=True)
class ChainPlan:
    """What every chain of one run does.

    Attributes:
        warmup_steps: Warm-up (or burn-in) iterations.
        num_samples: Draws kept.
        num_chains: Chains in the run (for progress lines).
        progress: ``True`` (a bar), ``"lines"`` or ``False``.
    """

    warmup_steps: int
    num_samples: int
    num_chains: int
    progress: bool | str


@dataclass(frozen=True)
class Chain:
    """One chain's draws ``(num_samples, d)`` in θ and its statistics."""

    theta: Tensor
    statistics: ChainStatistics


def run_steps(
    stepper: ChainStepper, warmup_steps: int, num_samples: int, thinning: int, hook: Callable | None = None
) -> Tensor:
    """Run a stepper through warm-up and sampling; returns the kept draws ``(num_samples, d)`` in θ.

    Args:
        stepper: The chain.
        warmup_steps: Iterations run first and discarded.
        num_samples: Draws kept.
        thinning: Iterations per kept draw after warm-up.
        hook: Called as ``hook(stepper, None, stage, iteration)`` after every iteration, each
            stage (``"Warmup"``, ``"Sample"``) counted from 0, as Pyro calls its ``hook_fn``.
    """
    for iteration in range(warmup_steps):
        stepper.step()
        if hook is not None:
            hook(stepper, None, "Warmup", iteration)
    kept = []
    for iteration in range(num_samples * thinning):
        stepper.step()
        if iteration % thinning == thinning - 1:
            kept.append(stepper.state())
        if hook is not None:
            hook(stepper, None, "Sample", iteration)
    return stepper.to_theta(torch.stack(kept))


def run_chain(kernel: Kernel, potential, seed: int, plan: ChainPlan, chain: int, hook: Callable | None = None) -> Chain:
    """One chain of ``kernel`` from ``seed``, with the plan's progress display around ``hook``."""
    iterations = plan.num_samples * kernel.thinning
    display = None
    if plan.progress == "lines":
        hook = ProgressLines(chain, plan.num_chains, plan.warmup_steps, iterations, hook)
    elif plan.progress is True:
        hook = display = ProgressBar(chain, plan.num_chains, plan.warmup_steps + iterations, hook)
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            stepper = kernel.setup(potential, seed, plan.warmup_steps, plan.warmup_steps + iterations)
            theta = run_steps(stepper, plan.warmup_steps, plan.num_samples, kernel.thinning, hook)
            return Chain(theta, stepper.statistics())
    finally:
        if display is not None:
            display.close()


def callback_hook(callback, chain: int) -> Callable | None:
    """The hook that forwards each iteration's step size to ``callback.on_iteration``."""
    if not callable(getattr(callback, "on_iteration", None)):
        return None

    def hook(stepper, params, stage, iteration) -> None:
        callback.on_iteration(chain, iteration, float(stepper.step_size))

    return hook


def counted_chain(
    kernel: Kernel, potential: WhitenedPotential, seed: int, plan: ChainPlan, chain: int, hook: Callable | None
) -> tuple[Chain, int, CacheInfo | None]:
    """A chain with the potential calls and region-cache counters it used."""
    likelihood = potential.likelihood
    before, calls = likelihood.cache_info(), potential.calls
    run = run_chain(kernel, potential, seed, plan, chain, hook)
    return run, potential.calls - calls, _cache_difference(before, likelihood.cache_info())


def _chain_in_worker(
    posterior: LogPosterior,
    center: Tensor,
    whitening: Tensor | None,
    kernel: Kernel,
    seed: int,
    plan: ChainPlan,
    chain: int,
):
    """A worker process's chain: the same potential rebuilt around the parent's whitening."""
    torch.set_num_threads(1)
    potential = WhitenedPotential(posterior, parameter_space(posterior), center, whitening)
    # a bar would interleave across processes; lines name their chain
    plan = replace(plan, progress="lines" if plan.progress else False)
    return counted_chain(kernel, potential, seed, plan, chain, None)


def parallel_chains(
    posterior: LogPosterior,
    potential: WhitenedPotential,
    kernel: Kernel,
    seeds: list[int],
    plan: ChainPlan,
    processes: int,
):
    """Chains in spawned processes (each with its own, initially empty, region cache)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    workers = min(processes, len(seeds))
    # each chain's process ends with this one: a killed sampler leaves nothing computing
    with ProcessPoolExecutor(
        workers, mp_context=get_context("spawn"), initializer=init_worker, initargs=(os.getpid(),)
    ) as pool:
        futures = [
            pool.submit(_chain_in_worker, posterior, potential.center, potential.whitening, kernel, seed, plan, i)
            for i, seed in enumerate(seeds)
        ]
        return [future.result() for future in futures]


def sum_caches(caches: list[CacheInfo | None]) -> CacheInfo | None:
    """Counters summed over chains (the cache's state as in the last)."""
    if not caches or caches[0] is None:
        return None
    return replace(caches[-1], **{k: sum(getattr(c, k) for c in caches) for k in CACHE_COUNTERS})


def _cache_difference(before: CacheInfo | None, after: CacheInfo | None) -> CacheInfo | None:
    """Counters accumulated between two snapshots (the cache's state as after)."""
    if before is None or after is None:
        return after
    return replace(after, **{k: getattr(after, k) - getattr(before, k) for k in CACHE_COUNTERS})
