r"""TensorBoard logging of MAP fits (posterior sampling's logger is ``inference.MCMCLogger``).

[`TensorBoardLogger`][] is a [`fit_map`][torch_mapirl.fit_map] callback writing the tags
``train/log_posterior``, ``train/log_likelihood``, ``train/log_prior``,
``train/grad_norm``, ``solver/cache_hit_rate``, ``solver/solves`` and, when the true weight is
known, ``eval/reward_error`` (‖w* − w^L‖₂), ``eval/value_loss`` (V* − V^L) and
``eval/policy_disagreement``; hyperparameters and final metrics go to the HParams tab at the end.
"""

from __future__ import annotations

import os

import torch
from torch import Tensor

from torch_mapirl import metrics
from torch_mapirl._arguments import check_int
from torch_mapirl._pictures import GridPictures, color_scale, with_legend
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting._fit_map import MAPResult, StepInfo
from torch_mapirl.mdp import greedy_policy, near_best, policy_evaluation, policy_iteration

__all__ = ["TensorBoardLogger", "write_series"]


class TensorBoardLogger:
    """Write a fit's progress to TensorBoard event files under ``log_dir``.

    Args:
        log_dir: Directory of the event files (created).
        true_weight: The true θ (``w*``); enables the ``eval/`` tags.
        true_reward: The true reward; derived from ``true_weight`` through the reward model's
            features when omitted (works for [`LinearReward`][torch_mapirl.LinearReward]).
        every: Log every this many steps (the first and last step are always logged).
        eval_every: Compute the ``eval/`` metrics (each costs an MDP solve) every this many steps.
        hparams: Hyperparameters to record at the end.
        pictures: A `GridPictures` of the MDP's grid
            (``envs.gridworld_pictures(size)``, ``envs.racetrack_pictures(track)``): images
            ``pictures/learned_reward``, ``pictures/greedy_policy`` (arrows over the learned
            reward) at the start, every ``picture_every`` steps and at the end, and
            ``pictures/true_reward`` once.
        picture_every: Steps between pictures (each costs an MDP solve for the greedy policy).
    """

    def __init__(
        self,
        log_dir: str | os.PathLike,
        *,
        true_weight: Tensor | None = None,
        true_reward: Tensor | None = None,
        every: int = 1,
        eval_every: int = 10,
        hparams: dict | None = None,
        pictures: GridPictures | None = None,
        picture_every: int = 25,
    ) -> None:
        from torch.utils.tensorboard import SummaryWriter

        check_int(every, "every")
        check_int(eval_every, "eval_every")
        check_int(picture_every, "picture_every")
        if pictures is not None and not isinstance(pictures, GridPictures):
            raise ArgumentError(f"pictures must be a GridPictures or None; got {type(pictures).__name__}")
        self.pictures, self.picture_every = pictures, picture_every
        self.log_dir = os.fspath(log_dir)
        self.writer = SummaryWriter(self.log_dir)
        self.true_weight = None if true_weight is None else torch.as_tensor(true_weight).detach()
        self.true_reward = None if true_reward is None else torch.as_tensor(true_reward).detach()
        self.every, self.eval_every = every, eval_every
        self.hparams = dict(hparams or {})
        self._true_solution: tuple[float, Tensor] | None = None
        self._solved: tuple[int, Tensor, Tensor, Tensor] | None = None
        self._last: StepInfo | None = None
        self._written: set[tuple[str, int]] = set()
        self.last_eval: dict[str, float] = {}

    def evaluate(self, info: StepInfo) -> dict[str, float]:
        """The ``eval/`` metrics at the current θ (empty without a true weight or reward)."""
        posterior = info.posterior
        mdp = posterior.likelihood.mdp
        out: dict[str, float] = {}
        weight = posterior.theta().detach()
        if self.true_weight is not None:
            self._check_true_weight(posterior.reward_model, weight)
            out["reward_error"] = metrics.reward_error(self.true_weight, weight)
        truth = self._truth(posterior)
        if truth is not None:
            # the metrics of metrics.value_loss / policy_disagreement, from one warm-started solve
            # of the learned reward (shared with the pictures) and one cached solve of the truth
            truth = truth.to(mdp.dtype)
            if self._true_solution is None:
                solved = policy_iteration(mdp, truth)
                self._true_solution = (float(mdp.initial @ solved.values), near_best(solved.q))
            true_value, true_sets = self._true_solution
            _, q = self._learned(info)
            learned_value = float(mdp.initial @ policy_evaluation(mdp, truth, greedy_policy(q)))
            out["value_loss"] = true_value - learned_value
            out["policy_disagreement"] = float((true_sets != near_best(q)).any(-1).to(torch.float64).mean())
        return out

    def _learned(self, info: StepInfo) -> tuple[Tensor, Tensor]:
        """The learned reward at ``info.step`` and its Q*: once per step, warm-started from the last solve."""
        if self._solved is None or self._solved[0] != info.step:
            mdp = info.posterior.likelihood.mdp
            with torch.no_grad():
                learned = info.posterior.reward_model().detach()
            start = None if self._solved is None else self._solved[1]
            solved = policy_iteration(mdp, learned, initial_policy=start)
            self._solved = (info.step, solved.policy, learned, solved.q)
        return self._solved[2], self._solved[3]

    def _truth(self, posterior) -> Tensor | None:
        """The true reward: given, or from ``true_weight`` through the reward model's ``reward_at``."""
        if self.true_reward is not None:
            return self.true_reward
        if self.true_weight is not None and hasattr(posterior.reward_model, "reward_at"):
            with torch.no_grad():
                return posterior.reward_model.reward_at(self.true_weight)
        return None

    def _check_true_weight(self, model, weight: Tensor) -> None:
        """``true_weight`` needs a reward model with ``reward_at`` (linear or tabular) of θ's size."""
        if not hasattr(model, "reward_at"):
            raise ArgumentError(
                f"true_weight= compares θ with a true weight, but the reward model {type(model).__name__} is not "
                "linear or tabular (it has no reward_at): pass true_reward= (the true reward tensor) instead"
            )
        if self.true_weight.numel() != weight.numel():
            raise ArgumentError(
                f"true_weight has {self.true_weight.numel()} entries but θ has {weight.numel()}: "
                "it must be a weight of the same reward model"
            )

    def __call__(self, info: StepInfo) -> bool:
        """Log the training tags every ``every`` steps and the ``eval/`` tags every ``eval_every``.

        Returns:
            ``False``: the logger never stops the fit.
        """
        self._last = info
        if info.step % self.every == 0:
            self._write_training(info)
        if info.step % self.eval_every == 0:
            self._write_eval(info)
        if self.pictures is not None and info.step % self.picture_every == 0:
            self._write_pictures(info)
        return False

    def _write_pictures(self, info: StepInfo) -> None:
        if ("pictures", info.step) in self._written:
            return
        self._written.add(("pictures", info.step))
        posterior, pictures = info.posterior, self.pictures
        learned, q = self._learned(info)
        state_reward = _state_values(learned)
        policy = greedy_policy(q).cpu().numpy()
        self._add_map("pictures/learned_reward", state_reward, info.step)
        arrows = pictures.policy_map(policy, state_reward)
        if arrows is not None:
            self.writer.add_image("pictures/greedy_policy", arrows, info.step, dataformats="HWC")
        truth = self._truth(posterior)
        if truth is not None and ("pictures", "truth") not in self._written:
            self._written.add(("pictures", "truth"))
            self._add_map("pictures/true_reward", _state_values(truth), 0)

    def _add_map(self, tag: str, values, step: int) -> None:
        """A value map with its colour bar, and the bar's scale in words as a text summary beside it."""
        self.writer.add_image(
            tag, with_legend(self.pictures.value_map(values), self.pictures.cell), step, dataformats="HWC"
        )
        self.writer.add_text(f"{tag}/colour_scale", color_scale(values), step)

    def _write_training(self, info: StepInfo) -> None:
        if ("train", info.step) in self._written:
            return
        self._written.add(("train", info.step))
        w = self.writer
        w.add_scalar("train/log_posterior", info.log_posterior, info.step)
        w.add_scalar("train/log_likelihood", info.log_likelihood, info.step)
        w.add_scalar("train/log_prior", info.log_prior, info.step)
        w.add_scalar("train/grad_norm", info.grad_norm, info.step)
        cache = info.cache_info
        if cache is not None:
            w.add_scalar("solver/cache_hit_rate", cache.hit_rate, info.step)
            w.add_scalar("solver/solves", cache.solves, info.step)

    def _write_eval(self, info: StepInfo) -> None:
        if ("eval", info.step) in self._written:
            return
        self._written.add(("eval", info.step))
        self.last_eval = self.evaluate(info)
        for name, value in self.last_eval.items():
            self.writer.add_scalar(f"eval/{name}", value, info.step)

    def on_end(self, result: MAPResult) -> None:
        """Log the final step and the hyperparameters with the final metrics; close the writer."""
        if self._last is not None:
            self._write_training(self._last)
            self._write_eval(self._last)
            if self.pictures is not None:
                self._write_pictures(self._last)
        final = {"hparam/log_posterior": result.log_posterior, "hparam/steps": result.steps}
        final.update({f"hparam/{k}": v for k, v in self.last_eval.items()})
        hparams = {k: v if isinstance(v, (int, float, str, bool)) else str(v) for k, v in self.hparams.items()}
        self.writer.add_hparams(hparams, final, run_name=".")
        self.writer.flush()
        self.writer.close()


def _state_values(reward: Tensor):
    """A state reward ``(S,)`` (state-action rewards averaged over actions) as a numpy array."""
    values = reward.detach().to("cpu", torch.float64)
    return (values.mean(-1) if values.dim() == 2 else values).numpy()


def write_series(
    log_dir: str | os.PathLike, series: dict[str, list[float]], *, final: dict[str, float], hparams: dict | None = None
) -> None:
    """Write a finished run that is not a ``fit_map`` fit (a baseline) as TensorBoard scalars.

    Args:
        log_dir: Directory of the event files (created).
        series: Tag → values, one per step (e.g. ``{"train/objective": history}``).
        final: Final metrics, written as ``eval/<name>`` at the last step and to the HParams tab.
        hparams: Hyperparameters of the run.
    """
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(os.fspath(log_dir))
    last = 0
    for tag, values in series.items():
        for step, value in enumerate(values):
            writer.add_scalar(tag, float(value), step)
        last = max(last, len(values) - 1)
    for name, value in final.items():
        writer.add_scalar(f"eval/{name}", float(value), last)
    clean = {k: v if isinstance(v, (int, float, str, bool)) else str(v) for k, v in (hparams or {}).items()}
    writer.add_hparams(clean, {f"hparam/{k}": float(v) for k, v in final.items()}, run_name=".")
    writer.flush()
    writer.close()
