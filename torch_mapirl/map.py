r"""MAP estimation by (projected) gradient ascent with standard torch optimizers (SPEC §5).

``fit_map`` minimizes ``−log P(R_θ | X)`` with any ``torch.optim`` optimizer (SGD, Adam, LBFGS,
…), projects θ onto the prior's box after every step (exact for a box, SPEC §4), and stops on a
step limit, on the relative change of the objective, or on the projected-gradient norm. The
region cache lives in the likelihood's :class:`~torch_mapirl.OptimalQ`, so Algorithm 1 is this
loop: every evaluation inside a known optimality region skips the MDP solve.

Long fits checkpoint atomically and resume; because every computation is deterministic on CPU,
an interrupted-and-resumed fit ends bit for bit where the uninterrupted one does.
"""

from __future__ import annotations

import enum
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._io import atomic_torch_save
from torch_mapirl.errors import ArgumentError, MapIRLError, NonFiniteError
from torch_mapirl.posterior import LogPosterior, flat_parameters
from torch_mapirl.projected import BoundedLBFGS
from torch_mapirl.solve import CacheInfo

__all__ = ["fit_map", "MAPResult", "MAPStatus", "StepInfo", "default_optimizer"]

_FORMAT = "torch_mapirl.fit_map.checkpoint"
_VERSION = 1


class MAPStatus(str, enum.Enum):
    """Why a fit stopped."""

    CONVERGED_RTOL = "converged_rtol"
    CONVERGED_GTOL = "converged_gtol"
    MAX_STEPS = "max_steps"
    STOPPED_BY_CALLBACK = "stopped_by_callback"


@dataclass(frozen=True)
class StepInfo:
    """What a callback sees after each step (step 0 is the starting point).

    Attributes:
        step: Steps taken so far.
        log_posterior: Objective at the current θ.
        log_likelihood: Its likelihood term.
        log_prior: Its prior term.
        grad_norm: Norm of the projected gradient of the log posterior.
        posterior: The :class:`LogPosterior` being fitted (read-only use, please).
        elapsed: Seconds of fitting so far (across resumes).
    """

    step: int
    log_posterior: float
    log_likelihood: float
    log_prior: float
    grad_norm: float
    posterior: LogPosterior
    elapsed: float

    @property
    def cache_info(self) -> CacheInfo | None:
        """Region-cache counters of the likelihood, if it uses ``Q*``."""
        return self.posterior.likelihood.cache_info()


@dataclass
class MAPResult:
    """The outcome of :func:`fit_map`.

    Attributes:
        weight: θ at the end (the reward model's parameters, flattened; ``w`` for a
            :class:`~torch_mapirl.LinearReward`).
        log_posterior: Final objective.
        log_likelihood: Its likelihood term.
        log_prior: Its prior term.
        steps: Optimizer steps taken.
        status: Why it stopped.
        runtime: Seconds spent fitting (across resumes).
        solver: Region-cache counters at the end (``None`` if the likelihood needs no ``Q*``).
        history: Log posterior after every step, starting with the initial point.
    """

    weight: Tensor
    log_posterior: float
    log_likelihood: float
    log_prior: float
    steps: int
    status: MAPStatus
    runtime: float
    solver: CacheInfo | None
    history: list[float] = field(default_factory=list)


def default_optimizer(parameters, bounds=None) -> torch.optim.Optimizer:
    """L-BFGS with a strong-Wolfe line search, one iteration per ``fit_map`` step.

    With a box (``bounds``, one ``(low, high)`` per parameter) it is
    :class:`~torch_mapirl.projected.BoundedLBFGS`: L-BFGS until a step leaves the box, then
    projected gradient with Armijo backtracking.

    ``max_eval`` must be set explicitly: torch derives it from ``max_iter`` (1.25·max_iter),
    which for one iteration per step would leave the line search a single evaluation.
    """
    if bounds is not None:
        return BoundedLBFGS(parameters, bounds)
    return torch.optim.LBFGS(
        parameters, lr=1.0, max_iter=1, max_eval=25, history_size=20, line_search_fn="strong_wolfe"
    )


class _Objective:
    """``−log posterior`` with gradient, memoized on the exact parameter values.

    ``fit_map`` evaluates the new point after each step for its stopping rule and callback;
    the optimizer's first closure call of the next step then costs nothing.
    """

    def __init__(self, posterior: LogPosterior, parameters: list[Tensor]) -> None:
        self.posterior, self.parameters = posterior, parameters
        self._key: list[Tensor] | None = None
        self._loss: Tensor | None = None
        self._grads: list[Tensor | None] = []

    def __call__(self) -> Tensor:
        if self._key is not None and all(torch.equal(k, p) for k, p in zip(self._key, self.parameters, strict=True)):
            for p, g in zip(self.parameters, self._grads, strict=True):
                p.grad = None if g is None else g.clone()
            return self._loss
        for p in self.parameters:
            p.grad = None
        loss = -self.posterior()
        loss.backward()
        self._key = [p.detach().clone() for p in self.parameters]
        self._grads = [None if p.grad is None else p.grad.detach().clone() for p in self.parameters]
        self._loss = loss.detach()
        return self._loss


def fit_map(
    posterior: LogPosterior,
    optimizer: torch.optim.Optimizer | Callable | None = None,
    *,
    max_steps: int = 500,
    rtol: float | None = 1e-9,
    gtol: float | None = 1e-6,
    callback: Callable[[StepInfo], bool | None] | list | tuple | None = None,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: int = 25,
    project: bool = True,
) -> MAPResult:
    r"""Maximize the log posterior; returns a :class:`MAPResult`.

    Args:
        posterior: The objective.
        optimizer: An optimizer over ``posterior``'s parameters, or a factory called with the
            parameters (a class such as ``torch.optim.Adam`` or a ``functools.partial``).
            Default: :func:`default_optimizer` (L-BFGS with strong Wolfe line search, switching
            to projected gradient once a step leaves the prior's box).
        max_steps: Step limit.
        rtol: Stop when ``|f_t − f_{t−1}| ≤ rtol·max(1, |f_t|)``; ``None`` disables.
        gtol: Stop when the projected-gradient norm ≤ gtol; ``None`` disables.
        callback: Called with a :class:`StepInfo` at step 0 and after every step; returning
            ``True`` stops the fit. An object with an ``on_end(result)`` method also gets the
            result (as :class:`~torch_mapirl.TensorBoardLogger` does). A list or tuple of
            callbacks is called in order.
        checkpoint: Path of a checkpoint file. If it exists, the fit resumes from it (a fit
            that had converged is only reloaded; one stopped by ``max_steps`` continues when
            ``max_steps`` is now larger); it is rewritten atomically every ``checkpoint_every``
            steps and at the end.
        checkpoint_every: Steps between checkpoints.
        project: Clamp θ into the prior's box after every step.

    Returns:
        The :class:`MAPResult`.

    Raises:
        NonFiniteError: The objective or its gradient is not finite; names the step.
        ArgumentError: Bad arguments or an incompatible checkpoint.
    """
    if not isinstance(posterior, LogPosterior):
        raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 0:
        raise ArgumentError(f"max_steps must be an int >= 0; got {max_steps!r}")
    if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise ArgumentError(f"checkpoint_every must be an int >= 1; got {checkpoint_every!r}")
    if isinstance(callback, (list, tuple)):
        callback = _Callbacks(callback)
    parameters = [p for p in posterior.reward_model.parameters() if p.requires_grad]
    bounds = _parameter_bounds(posterior, parameters) if project else None
    optimizer = default_optimizer(parameters, bounds) if optimizer is None else _make_optimizer(optimizer, parameters)
    objective = _Objective(posterior, parameters)

    step, history, elapsed, status = 0, [], 0.0, None
    if checkpoint is not None and os.path.exists(checkpoint):
        step, history, elapsed, status = _load_checkpoint(checkpoint, posterior, optimizer, parameters)
        if status == MAPStatus.MAX_STEPS.value and step < max_steps:
            status = None  # a step-limited fit asked to go further: continue it
    if status is not None:  # the checkpointed fit had finished
        _project(parameters, bounds)
        info = _evaluate(objective, posterior, parameters, bounds, step, elapsed)
        return _finish(info, step, MAPStatus(status), elapsed, history, callback)

    started = time.perf_counter() - elapsed
    if step == 0:
        _project(parameters, bounds)
    info = _evaluate(objective, posterior, parameters, bounds, step, elapsed)
    if not history:
        history.append(info.log_posterior)
    stop = bool(callback(info)) if callback is not None and step == 0 else False
    status = MAPStatus.STOPPED_BY_CALLBACK if stop else None
    while status is None:
        if step >= max_steps:
            status = MAPStatus.MAX_STEPS
            break
        if gtol is not None and info.grad_norm <= gtol:
            status = MAPStatus.CONVERGED_GTOL
            break
        previous = info.log_posterior
        optimizer.step(objective)
        _project(parameters, bounds)
        step += 1
        info = _evaluate(objective, posterior, parameters, bounds, step, time.perf_counter() - started)
        history.append(info.log_posterior)
        if callback is not None and callback(info):
            status = MAPStatus.STOPPED_BY_CALLBACK
        elif rtol is not None and abs(info.log_posterior - previous) <= rtol * max(1.0, abs(info.log_posterior)):
            status = MAPStatus.CONVERGED_RTOL
        if checkpoint is not None and (step % checkpoint_every == 0 or status is not None):
            _save_checkpoint(checkpoint, posterior, optimizer, step, history, info.elapsed,
                             None if status is None else status.value)
    elapsed = time.perf_counter() - started
    if checkpoint is not None:
        _save_checkpoint(checkpoint, posterior, optimizer, step, history, elapsed, status.value)
    return _finish(info, step, status, elapsed, history, callback)


def _finish(info, step, status, elapsed, history, callback) -> MAPResult:
    result = MAPResult(
        weight=flat_parameters(info.posterior.reward_model).detach().clone(),
        log_posterior=info.log_posterior,
        log_likelihood=info.log_likelihood,
        log_prior=info.log_prior,
        steps=step,
        status=status,
        runtime=elapsed,
        solver=info.cache_info,
        history=list(history),
    )
    on_end = getattr(callback, "on_end", None)
    if callable(on_end):
        on_end(result)
    return result


class _Callbacks:
    """Several callbacks as one: all are called; any of them may stop the fit."""

    def __init__(self, callbacks) -> None:
        self.callbacks = list(callbacks)

    def __call__(self, info: StepInfo) -> bool:
        return any([bool(callback(info)) for callback in self.callbacks])

    def on_end(self, result: MAPResult) -> None:
        for callback in self.callbacks:
            on_end = getattr(callback, "on_end", None)
            if callable(on_end):
                on_end(result)


def _make_optimizer(optimizer, parameters) -> torch.optim.Optimizer:
    if isinstance(optimizer, torch.optim.Optimizer):
        given = {id(p) for group in optimizer.param_groups for p in group["params"]}
        if given != {id(p) for p in parameters}:
            raise ArgumentError("optimizer must hold exactly the reward model's trainable parameters")
        return optimizer
    if callable(optimizer):
        made = optimizer(parameters)
        if not isinstance(made, torch.optim.Optimizer):
            raise ArgumentError(f"optimizer factory returned {type(made).__name__}, not a torch Optimizer")
        return made
    raise ArgumentError(f"optimizer must be a torch Optimizer, a factory or None; got {type(optimizer).__name__}")


def _parameter_bounds(posterior: LogPosterior, parameters: list[Tensor]):
    """Per-parameter ``(low, high)`` slices of the prior's box, or ``None`` without a box."""
    prior = posterior.prior
    if prior is None or prior.bounds is None:
        return None
    total = sum(p.numel() for p in parameters)
    low, high = (b.to(parameters[0].dtype).expand(total).reshape(-1) for b in prior.bounds)
    out, offset = [], 0
    for p in parameters:
        n = p.numel()
        out.append((low[offset:offset + n].reshape(p.shape), high[offset:offset + n].reshape(p.shape)))
        offset += n
    return out


@torch.no_grad()
def _project(parameters, bounds) -> None:
    if bounds is None:
        return
    for p, (low, high) in zip(parameters, bounds, strict=True):
        p.copy_(torch.maximum(low, torch.minimum(high, p)))


def _evaluate(objective, posterior, parameters, bounds, step, elapsed) -> StepInfo:
    try:
        loss = objective()
    except NonFiniteError as error:
        raise NonFiniteError(f"the log posterior is not finite at step {step}: {error}") from error
    except MapIRLError as error:
        raise type(error)(f"evaluating the log posterior failed at step {step}: {error}") from error
    grads = [torch.zeros_like(p) if p.grad is None else p.grad for p in parameters]
    if not torch.isfinite(loss) or not all(bool(torch.isfinite(g).all()) for g in grads):
        bad = "objective" if not torch.isfinite(loss) else "gradient"
        raise NonFiniteError(
            f"the {bad} of the log posterior is not finite at step {step} "
            f"(log posterior {-float(loss)}, θ finite: {all(bool(torch.isfinite(p).all()) for p in parameters)})"
        )
    return StepInfo(
        step=step,
        log_posterior=-float(loss),
        log_likelihood=float(posterior.last_log_likelihood),
        log_prior=float(posterior.last_log_prior),
        grad_norm=_projected_gradient_norm(parameters, grads, bounds),
        posterior=posterior,
        elapsed=elapsed,
    )


def _projected_gradient_norm(parameters, grads, bounds) -> float:
    """Norm of the ascent direction ``−∇loss`` with components pushing out of the box removed."""
    total = 0.0
    for index, (p, g) in enumerate(zip(parameters, grads, strict=True)):
        ascent = -g
        if bounds is not None:
            low, high = bounds[index]
            blocked = ((p <= low) & (ascent < 0)) | ((p >= high) & (ascent > 0))
            ascent = torch.where(blocked, torch.zeros_like(ascent), ascent)
        total += float((ascent * ascent).sum())
    return math.sqrt(total)


def _save_checkpoint(path, posterior, optimizer, step, history, elapsed, status) -> None:
    payload = {
        "format": _FORMAT,
        "version": _VERSION,
        "step": step,
        "history": list(history),
        "elapsed": elapsed,
        "status": status,
        "reward_model": posterior.reward_model.state_dict(),
        "optimizer": optimizer.state_dict(),
    }
    atomic_torch_save(payload, path)


def _load_checkpoint(path, posterior, optimizer, parameters):
    payload = torch.load(path, weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != _FORMAT:
        raise ArgumentError(f"{path} is not a fit_map checkpoint")
    if payload.get("version") != _VERSION:
        raise ArgumentError(f"{path} has checkpoint version {payload.get('version')}, expected {_VERSION}")
    posterior.reward_model.load_state_dict(payload["reward_model"])
    try:
        optimizer.load_state_dict(payload["optimizer"])
    except (ValueError, KeyError) as error:
        raise ArgumentError(f"{path} was written by a different optimizer: {error}") from error
    return payload["step"], payload["history"], payload["elapsed"], payload["status"]
