r"""BIRL by PolicyWalk (Ramachandran & Amir 2007; docs/math.md, PolicyWalk): the paper's baseline, one chain.

The walk itself is the kernel [`inference.PolicyWalk`][torch_mapirl.inference.PolicyWalk]
(Metropolis–Hastings on the prior box's lattice, one coordinate ``±δ`` per step), stepped by the
one loop every sampler runs in. This class is the baseline as Table 2 and Figure 2 use it: one
chain of ``num_samples`` steps over a posterior whose reward model has ``reward_at(weight)``,
its burn-in a fraction of the chain, and a result that keeps the whole trace with its log
posteriors and timings. The estimate is the mean of the samples after burn-in.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl import inference
from torch_mapirl._arguments import as_generator, check_int
from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError
from torch_mapirl.inference import PolicyWalkStepper, PosteriorSamples, run_steps
from torch_mapirl.qstar import CacheInfo

__all__ = ["PolicyWalk", "PolicyWalkResult"]


@dataclass
class PolicyWalkResult(PosteriorSamples):
    """A PolicyWalk run: [`PosteriorSamples`][torch_mapirl.PosteriorSamples] (one chain) plus the whole trace.

    ``samples`` holds the draws after burn-in as ``(1, n − burn_in, d)``, so PolicyWalk is
    judged by the same diagnostics (``ess``, ``rhat``, ``action_probabilities``) as NUTS;
    ``mean`` is their mean, the PolicyWalk estimate.

    Attributes:
        trace: ``(n, d)`` every state of the chain, burn-in included.
        log_posterior: ``(n,)`` log posterior of each state.
        burn_in: Number of leading states not in ``samples``.
        acceptance_rate: Accepted proposals / proposals.
        runtime: Seconds (the same as ``elapsed``).
        solver: Region-cache counters of the likelihood (MDP solves, hits).
        sample_times: ``(n,)`` seconds since the start when each state was recorded (for
            error-versus-CPU-time curves such as Figure 2).
    """

    trace: Tensor | None = None
    log_posterior: Tensor | None = None
    burn_in: int = 0
    acceptance_rate: float = 0.0
    runtime: float = 0.0
    solver: CacheInfo | None = None
    sample_times: Tensor | None = None


def _burn_in_count(burn_in: float | int, num_samples: int) -> int:
    """The number of burn-in samples for a fraction or a count.

    Raises:
        ArgumentError: A fraction outside [0, 1) or a count outside [0, num_samples).
    """
    if isinstance(burn_in, float):
        if not 0.0 <= burn_in < 1.0:
            raise ArgumentError(f"burn_in as a fraction must lie in [0, 1); got {burn_in}")
        burn_in = int(burn_in * num_samples)
    if isinstance(burn_in, bool) or not isinstance(burn_in, int) or not 0 <= burn_in < num_samples:
        raise ArgumentError(f"burn_in must be a fraction in [0, 1) or an int in [0, num_samples); got {burn_in!r}")
    return burn_in


class PolicyWalk:
    r"""Grid-walk MCMC over the weights of a [`LogPosterior`][torch_mapirl.LogPosterior].

    Args:
        posterior: Posterior whose reward model has ``reward_at(weight)`` (e.g.
            [`LinearReward`][torch_mapirl.LinearReward]) and whose prior has a box.
        step_size: Lattice spacing δ; default ``0.05·(high − low)/2`` (docs/math.md, PolicyWalk).
        num_samples: Chain length n.
        burn_in: Fraction (in [0, 1)) or number of leading samples dropped from the mean.
        generator: The only source of randomness (an int seeds a new generator).
        initial: Starting weight (snapped to the lattice); a uniform lattice point by default.

    Raises:
        ArgumentError: The prior has no box, the reward model cannot evaluate other weights, or
            an argument is out of range.
    """

    def __init__(
        self,
        posterior: LogPosterior,
        *,
        step_size: float | None = None,
        num_samples: int = 10_000,
        burn_in: float | int = 0.2,
        generator: torch.Generator | int = 0,
        initial: Tensor | None = None,
    ) -> None:
        if not isinstance(posterior, LogPosterior):
            raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
        if not callable(getattr(posterior.reward_model, "reward_at", None)):
            raise ArgumentError("PolicyWalk needs a reward model with reward_at(weight), e.g. LinearReward")
        check_int(num_samples, "num_samples")
        self.posterior = posterior
        # the likelihood from one solve, in closed form where the pieces state it
        self._evaluation = PosteriorEvaluation(posterior)
        theta = posterior.theta().detach()
        self.dimension, self.dtype = theta.numel(), theta.dtype
        lattice = inference.PolicyWalk(step_size=step_size).lattice(posterior.prior, self.dimension, self.dtype)
        self.low, self.high, self.step_size, self.levels = lattice
        self.num_samples, self.burn_in = num_samples, _burn_in_count(burn_in, num_samples)
        self.generator = as_generator(generator)
        self.initial = initial

    def weight_of(self, lattice: Tensor) -> Tensor:
        """The weight of lattice coordinates ``k``: ``low + k δ``."""
        return self.low + lattice.to(self.dtype) * self.step_size

    @torch.no_grad()
    def log_posterior(self, weight: Tensor) -> float:
        """``log P(w) + log P(X | R_w)`` (``−∞`` outside the prior's support)."""
        log_prior = float(self.posterior.prior(weight))
        if log_prior == -math.inf:
            return log_prior
        return log_prior + float(self._evaluation.log_likelihood(weight.reshape(-1)))

    def _start(self) -> Tensor | None:
        """``initial`` snapped to the lattice (``None``: the stepper draws a uniform lattice point)."""
        if self.initial is None:
            return None
        initial = torch.as_tensor(self.initial, dtype=self.dtype).reshape(-1)
        if initial.numel() != self.dimension:
            raise ArgumentError(f"initial must have {self.dimension} entries; got {initial.numel()}")
        snapped = torch.round((initial - self.low) / self.step_size).to(torch.int64)
        return snapped.clamp(torch.zeros_like(self.levels), self.levels)

    def run(self, *, warn: bool = True) -> PolicyWalkResult:
        """Run the chain; returns a [`PolicyWalkResult`][].

        Args:
            warn: Raise a [`SamplerWarning`][torch_mapirl.errors.SamplerWarning] naming what makes the
                draws unreliable (bulk ESS below 100, coordinates that never moved), if anything.

        Returns:
            The result.
        """
        start_time = time.perf_counter()
        stepper = PolicyWalkStepper(
            self.log_posterior, self.low, self.step_size, self.levels, self.generator, self.num_samples, self._start()
        )
        trace = torch.empty(self.num_samples, self.dimension, dtype=self.dtype)
        log_posteriors = torch.empty(self.num_samples, dtype=torch.float64)
        elapsed = torch.empty(self.num_samples, dtype=torch.float64)

        def record(walk, params, stage, iteration) -> None:  # every state, burn-in included
            step = iteration if stage == "Warmup" else self.burn_in + iteration
            trace[step], log_posteriors[step] = walk.state(), walk.current
            elapsed[step] = time.perf_counter() - start_time

        draws = run_steps(stepper, self.burn_in, self.num_samples - self.burn_in, 1, record)
        runtime = time.perf_counter() - start_time
        solver = self.posterior.likelihood.cache_info()
        statistics = stepper.statistics()
        result = PolicyWalkResult(
            samples=draws[None],
            kernel="policy_walk",
            acceptance=torch.tensor([statistics.acceptance], dtype=torch.float64),
            divergences=torch.zeros(1, dtype=torch.int64),
            step_size=torch.tensor([self.step_size], dtype=torch.float64),
            elapsed=runtime,
            potential_calls=stepper.evaluations,
            cache=solver,
            warmup_steps=self.burn_in,
            trace=trace,
            log_posterior=log_posteriors,
            burn_in=self.burn_in,
            acceptance_rate=statistics.acceptance,
            runtime=runtime,
            solver=solver,
            sample_times=elapsed,
        )
        if warn:
            result.warn_if_unreliable("PolicyWalk")
        return result
