"""One MAP fit as a run: the driver behind ``scripts/train.py``."""

from __future__ import annotations

import functools
import math
import sys
import time

import torch

from mapirl_paper.problems import algorithm_name, build_posterior, make_problem
from torch_mapirl import metrics
from torch_mapirl.fitting import LBFGS_DEFAULTS, StepInfo, TensorBoardLogger, default_optimizer, fit_map
from torch_mapirl.studies import RunDirectory

__all__ = ["train", "OPTIMIZERS", "DEFAULTS"]

_BAR = "{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]"

OPTIMIZERS = {
    "lbfgs": lambda lr: (
        default_optimizer if lr is None else functools.partial(torch.optim.LBFGS, **{**LBFGS_DEFAULTS, "lr": lr})
    ),
    "adam": lambda lr: functools.partial(torch.optim.Adam, lr=0.01 if lr is None else lr),
    "sgd": lambda lr: functools.partial(torch.optim.SGD, lr=1e-4 if lr is None else lr),
}

DEFAULTS = {
    "env": "gridworld",
    "size": 24,
    "block": 4,
    "likelihood": "boltzmann",
    "prior": "gaussian",
    "beta": 100.0,
    "optimizer": "lbfgs",
    "lr": None,
    "steps": 500,
    "seed": 0,
    "log_dir": "runs",
    "experiment": "train",
    "cache": "cached",
    "trajectories": 10,
    "horizon": 50,
    "eval_every": 10,
    "progress": None,
    "run_name": None,
    "overwrite": False,
}


class _MetricsRecorder:
    """Collects one ``metrics.csv`` row per step, with the logger's latest eval metrics."""

    def __init__(self, run: RunDirectory, logger: TensorBoardLogger) -> None:
        self.run, self.logger = run, logger

    def __call__(self, info: StepInfo) -> bool:
        cache = info.cache_info
        row = {
            "step": info.step,
            "log_posterior": info.log_posterior,
            "log_likelihood": info.log_likelihood,
            "log_prior": info.log_prior,
            "grad_norm": info.grad_norm,
            "seconds": info.elapsed,
        }
        if cache is not None:
            row.update(cache_hits=cache.hits, cache_misses=cache.misses, solves=cache.solves)
        if info.step % self.logger.eval_every == 0:
            row.update(self.logger.last_eval)
        self.run.add_metrics(row)
        return False


class _Progress:
    """A tqdm bar on a terminal (silent otherwise, or without tqdm), measured in convergence.

    Fits stop on the relative-change rule long before the step cap, so the bar counts the
    orders of magnitude the relative change has fallen, out of the orders it must fall to
    reach ``rtol`` (0–100 %); tqdm's ETA then follows the convergence rate, not the cap.
    """

    def __init__(self, total: int, enabled: bool | None, rtol: float = 1e-9) -> None:
        self.bar, self.rtol, self.cap = None, rtol, total
        self._previous: float | None = None
        self._first_change: float | None = None
        if enabled is None:
            enabled = sys.stderr.isatty()
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:  # tqdm is an optional extra
                return
            self.bar = tqdm(total=100, desc="MAP (converging)", unit="%", leave=False, bar_format=_BAR)

    def __call__(self, info: StepInfo) -> bool:
        previous, self._previous = self._previous, info.log_posterior
        if self.bar is None or previous is None:
            return False
        change = abs(info.log_posterior - previous) / max(1.0, abs(info.log_posterior))
        self.bar.n = round(100 * self.fraction(change))
        self.bar.set_postfix(step=f"{info.step}/{self.cap}", log_post=f"{info.log_posterior:.2f}")
        self.bar.refresh()
        return False

    def fraction(self, change: float) -> float:
        """How far ``change`` has fallen from the first step's toward ``rtol``, on a log scale."""
        if self._first_change is None:
            self._first_change = max(change, self.rtol * 10)
        if change <= self.rtol:
            return 1.0
        span = math.log(self._first_change / self.rtol)
        return min(1.0, max(0.0, math.log(self._first_change / max(change, 1e-300)) / span))

    def on_end(self, result) -> None:
        if self.bar is not None:
            self.bar.close()


def _pictures(config: dict):
    """Reward and policy pictures for a gridworld run (``None`` for the chain)."""
    if config["env"] != "gridworld":
        return None
    from torch_mapirl.envs import gridworld_pictures  # gymnasium is imported only here

    return gridworld_pictures(config["size"])


def train(**options) -> dict:
    """Fit one configuration and write its run directory; returns the summary.

    Keyword arguments override `DEFAULTS`.
    """
    config = {**DEFAULTS, **options}
    unknown = set(options) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"unknown options: {sorted(unknown)}")
    problem = make_problem(
        config["env"],
        size=config["size"],
        block=config["block"],
        seed=config["seed"],
        trajectories=config["trajectories"],
        horizon=config["horizon"],
    )
    algorithm = algorithm_name(config["likelihood"], config["prior"])
    posterior = build_posterior(
        problem, config["likelihood"], config["prior"], beta=config["beta"], cache=config["cache"]
    )
    run = RunDirectory(
        config["log_dir"],
        config["experiment"],
        problem.name,
        algorithm,
        config["seed"],
        run_name=config["run_name"],
        overwrite=config["overwrite"],
    )
    run.write_json("config.json", {**config, "algorithm": algorithm, "env_name": problem.name})
    logger = TensorBoardLogger(
        run.path,
        true_weight=problem.true_weight,
        eval_every=config["eval_every"],
        hparams={k: v for k, v in config.items() if v is not None},
        pictures=_pictures(config),
    )
    callbacks = [logger, _MetricsRecorder(run, logger), _Progress(config["steps"], config["progress"])]
    # torch imports torch._dynamo (about 1.5 s, once per process) when the first optimizer is built:
    # import it before the clock starts, so that the seconds printed are the fit's own
    import torch._dynamo  # noqa: F401

    start = time.perf_counter()
    result = fit_map(
        posterior, OPTIMIZERS[config["optimizer"]](config["lr"]), max_steps=config["steps"], callback=callbacks
    )
    seconds = time.perf_counter() - start
    learned = posterior.reward_model().detach()
    cache = result.solver
    summary = {
        "algorithm": algorithm,
        "env": problem.name,
        "seed": config["seed"],
        "reward_error": metrics.reward_error(problem.true_weight, result.weight),
        "value_loss": metrics.value_loss(problem.mdp, problem.true_reward, learned),
        "policy_disagreement": metrics.policy_disagreement(problem.mdp, problem.true_reward, learned),
        "log_posterior": result.log_posterior,
        "steps": result.steps,
        "status": result.status.value,
        "cache_hits": 0 if cache is None else cache.hits,
        "cache_misses": 0 if cache is None else cache.misses,
        "cache_hit_rate": 0.0 if cache is None else cache.hit_rate,
        "solves": 0 if cache is None else cache.solves,
        "seconds": seconds,
        "log_dir": run.path,
        "weight": result.weight.tolist(),
    }
    run.write_metrics()
    run.write_json("summary.json", summary)
    return summary
