r"""Running Pyro chains on a whitened potential: one here, or several in spawned workers.

Each chain's randomness comes from its own seed with torch's global generator forked around
it, so a chain's draws are the same whether it runs here or in a worker process.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from types import SimpleNamespace

import torch
from torch import Tensor

from torch_mapirl._optional import require
from torch_mapirl._parent_watch import init_worker
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.inference._elliptical import elliptical_chain, reference_gaussian
from torch_mapirl.inference._potential import WhitenedPotential, parameter_space
from torch_mapirl.inference._progress_lines import ProgressLines
from torch_mapirl.qstar import CACHE_COUNTERS, CacheInfo

__all__ = ["Chain", "run_chain", "counted_chain", "parallel_chains", "sum_caches", "iteration_hook"]


@dataclass(frozen=True)
class Chain:
    """One chain's draws and statistics.

    ``evaluations``: log-density calls per iteration; ``blocks``: slice updates per iteration
    (the elliptical sampler's).
    """

    theta: Tensor
    acceptance: float
    divergences: int
    step_size: float
    evaluations: float = math.nan
    blocks: int = 1


# what a hook reads from a kernel without a step size (the elliptical slice sampler)
_NO_STEP = SimpleNamespace(step_size=math.nan)


def iteration_hook(callback, chain: int):
    """Pyro's ``hook_fn`` forwarding each iteration's step size to ``callback``."""
    if not callable(getattr(callback, "on_iteration", None)):
        return None

    def hook(kernel, params, stage, iteration) -> None:
        callback.on_iteration(chain, iteration, float(kernel.step_size))

    return hook


def run_chain(potential, seed: int, options: dict, hook):
    """One chain from a draw of the whitened Gaussian: Pyro's, or the elliptical slice sampler's."""
    hook = _with_progress_lines(options, hook)
    if options["kernel"] == "elliptical":
        return _elliptical(potential, seed, options, hook)
    return _pyro_chain(potential, seed, options, hook)


def _with_progress_lines(options: dict, hook):
    if options["progress"] != "lines":
        return hook
    return ProgressLines(
        options.get("chain", 0),
        options.get("num_chains", 1),
        options["warmup_steps"],
        options["num_samples"] * options["thinning"],
        hook,
    )


def _elliptical(potential, seed: int, options: dict, hook) -> Chain:
    """An elliptical slice chain from the same whitened start a Pyro chain would take."""
    generator = torch.Generator().manual_seed(seed)
    space = potential.space
    z = torch.randn(space.dimension, generator=generator, dtype=space.dtype)
    with torch.no_grad():
        start = potential.theta_of_u(potential.u_of_z(z))
    reference = reference_gaussian(potential.prior, space.dimension, space.dtype, generator)
    run = elliptical_chain(
        potential.log_posterior_value,  # in θ-space: a box is a wall the slice test meets, not a bijection
        reference,
        start,
        warmup_steps=options["warmup_steps"],
        num_samples=options["num_samples"],
        thinning=options["thinning"],
        generator=generator,
        blocks=options["blocks"],
        hook=None if hook is None else (lambda stage, iteration: hook(_NO_STEP, None, stage, iteration)),
    )
    return Chain(
        theta=run.draws,
        acceptance=1.0,
        divergences=0,
        step_size=math.nan,
        evaluations=run.evaluations,
        blocks=run.blocks,
    )


def _pyro_chain(potential, seed: int, options: dict, hook) -> Chain:
    """One Pyro chain, with torch's global RNG forked."""
    mcmc = require("pyro.infer.mcmc", "mcmc", "sample_posterior (NUTS/HMC on Pyro)")
    HMC, MCMC, NUTS = mcmc.HMC, mcmc.MCMC, mcmc.NUTS

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        z0 = torch.randn(potential.space.dimension, dtype=potential.space.dtype)
        shared = {key: options[key] for key in ("target_accept_prob", "adapt_mass_matrix", "full_mass")}
        if options["kernel"] == "nuts":
            sampler = NUTS(potential_fn=potential, max_tree_depth=options["max_tree_depth"], **shared)
        else:
            sampler = HMC(potential_fn=potential, num_steps=options["num_steps"], **shared)
        thinning = options["thinning"]
        mcmc = MCMC(
            sampler,
            num_samples=options["num_samples"] * thinning,
            warmup_steps=options["warmup_steps"],
            initial_params={"z": z0},
            disable_progbar=options["progress"] is not True,
            hook_fn=hook,
        )
        mcmc.run()
        diagnostics = mcmc.diagnostics()
    z = mcmc.get_samples()["z"].to(potential.space.dtype)[thinning - 1 :: thinning]
    with torch.no_grad():
        theta = potential.theta_of_u(potential.u_of_z(z))
    return Chain(
        theta=theta,
        acceptance=float(diagnostics["acceptance rate"]["chain 0"]),
        divergences=len(diagnostics["divergences"]["chain 0"]),
        step_size=float(sampler.step_size),
    )


def counted_chain(potential: WhitenedPotential, seed: int, options: dict, hook) -> tuple[Chain, int, CacheInfo | None]:
    """A chain with the potential calls and region-cache counters it used."""
    likelihood = potential.likelihood
    before, calls = likelihood.cache_info(), potential.calls
    chain = run_chain(potential, seed, options, hook)
    return chain, potential.calls - calls, _cache_difference(before, likelihood.cache_info())


def _chain_in_worker(posterior: LogPosterior, center: Tensor, whitening: Tensor | None, seed: int, options: dict):
    """A worker process's chain: the same potential rebuilt around the parent's whitening."""
    torch.set_num_threads(1)
    potential = WhitenedPotential(posterior, parameter_space(posterior), center, whitening)
    # a bar would interleave across processes; lines name their chain
    progress = "lines" if options["progress"] else False
    return counted_chain(potential, seed, {**options, "progress": progress}, None)


def parallel_chains(posterior: LogPosterior, potential: WhitenedPotential, seeds: list[int], options: dict, processes):
    """Chains in spawned processes (each with its own, initially empty, region cache)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    workers = min(processes, len(seeds))
    # each chain's process ends with this one: a killed sampler leaves nothing computing
    with ProcessPoolExecutor(
        workers, mp_context=get_context("spawn"), initializer=init_worker, initargs=(os.getpid(),)
    ) as pool:
        futures = [
            pool.submit(
                _chain_in_worker, posterior, potential.center, potential.whitening, seed, {**options, "chain": i}
            )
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
