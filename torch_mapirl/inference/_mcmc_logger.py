r"""TensorBoard logging of posterior sampling: a [`sample_posterior`][torch_mapirl.sample_posterior] callback.

Beside the samplers it logs; like the fit's logger it imports TensorBoard only when one is made.
"""

from __future__ import annotations

import os

import torch

from torch_mapirl._arguments import check_int
from torch_mapirl._pictures import GridPictures, color_scale, with_legend
from torch_mapirl.errors import ArgumentError

__all__ = ["MCMCLogger"]


class MCMCLogger:
    """A [`sample_posterior`][torch_mapirl.sample_posterior] callback writing the sampler to TensorBoard.

    Per iteration (every ``every``): ``mcmc/step_size`` of each chain (warm-up included, where
    adaptation shows). At the end: ``mcmc/ess_min``, ``mcmc/ess_median``, ``mcmc/rhat_max``
    (several chains), ``mcmc/acceptance``, ``mcmc/divergences``, ``mcmc/seconds_per_effective_sample``
    and ``solver/cache_hit_rate``.

    With ``pictures`` also the images ``pictures/posterior_mean`` and ``pictures/posterior_std``:
    the mean and standard deviation over the draws of each state's reward.

    Args:
        log_dir: Directory of the event files (created).
        every: Log the step size every this many iterations.
        pictures: A `GridPictures` of the MDP's grid, or ``None``.
        reward_of (Callable[[Tensor], Tensor] | None): Maps draws ``(n, d)`` to rewards ``(n, S)`` or ``(n, S, A)``
            (e.g. ``mdp.linear_reward``); θ is the reward itself when omitted.
    """

    def __init__(
        self,
        log_dir: str | os.PathLike,
        *,
        every: int = 10,
        pictures: GridPictures | None = None,
        reward_of=None,
    ) -> None:
        from torch.utils.tensorboard import SummaryWriter

        check_int(every, "every")
        if pictures is not None and not isinstance(pictures, GridPictures):
            raise ArgumentError(f"pictures must be a GridPictures or None; got {type(pictures).__name__}")
        self.log_dir = os.fspath(log_dir)
        self.writer = SummaryWriter(self.log_dir)
        self.every, self.pictures, self.reward_of = every, pictures, reward_of

    def on_iteration(self, chain: int, iteration: int, step_size: float) -> None:
        """Record the step size of ``chain`` at global ``iteration`` (warm-up counts)."""
        if iteration % self.every == 0:
            self.writer.add_scalar(f"mcmc/step_size/chain{chain}", step_size, iteration)

    def on_end(self, samples) -> None:
        """Write the run's diagnostics (a [`PosteriorSamples`][torch_mapirl.PosteriorSamples]) and close."""
        for tag, value in samples.overview().items():
            if isinstance(value, (int, float)) and tag not in ("chains", "draws"):
                group = "solver" if tag == "cache_hit_rate" else "mcmc"
                self.writer.add_scalar(f"{group}/{tag}", value, samples.num_draws)
        if self.pictures is not None:
            draws = samples.samples.reshape(-1, samples.samples.shape[-1])
            rewards = draws if self.reward_of is None else self.reward_of(draws)
            rewards = rewards.detach().to("cpu", torch.float64)
            states = rewards.mean(-1) if rewards.dim() == 3 else rewards
            for name, values in (("posterior_mean", states.mean(0)), ("posterior_std", states.std(0))):
                image = with_legend(self.pictures.value_map(values.numpy()), self.pictures.cell)
                self.writer.add_image(f"pictures/{name}", image, samples.num_draws, dataformats="HWC")
                self.writer.add_text(f"pictures/{name}/colour_scale", color_scale(values.numpy()), samples.num_draws)
        self.writer.close()
