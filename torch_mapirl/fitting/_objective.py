r"""The objective of a [`fit_map`][torch_mapirl.fit_map] fit and the evaluation of each point.

[`Objective`][] is ``−log posterior`` with its gradient, memoized on the exact parameter
values, computed by the posterior's one evaluation (``torch_mapirl._evaluation``: closed forms where
the pieces state them, autograd elsewhere) when θ is the reward model's parameters, else through
the module's forward and autograd:
``fit_map`` evaluates each new point for its stopping rules and callbacks, and the
optimizer's first closure call of the next step then costs nothing. [`evaluate`][] turns one
evaluation into a [`StepInfo`][], checking that it is finite; errors raised while evaluating
or stepping keep their type and get a note naming the step.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_mapirl._evaluation import PosteriorEvaluation
from torch_mapirl._posterior import LogPosterior, flat_parameters
from torch_mapirl.errors import NonFiniteError
from torch_mapirl.fitting._optimizers import feasible_ascent
from torch_mapirl.fitting._records import StepInfo

__all__ = ["Objective", "evaluate", "take_step", "projected_gradient_norm", "add_note"]


class Objective:
    """``−log posterior`` with gradient, memoized on the exact parameter values.

    Args:
        posterior: The posterior being fitted.
        parameters: Its trainable parameters (those the optimizer holds).
    """

    def __init__(self, posterior: LogPosterior, parameters: list[Tensor]) -> None:
        self.posterior, self.parameters = posterior, parameters
        self._evaluation = _evaluation_of(posterior, parameters)
        self._key: list[Tensor] | None = None
        self._loss: Tensor | None = None
        self._grads: list[Tensor | None] = []
        #: Evaluations of the posterior so far (memoized calls not counted), for messages.
        self.evaluations = 0

    def is_current(self) -> bool:
        """Whether the parameters hold exactly the values of the last evaluation.

        Returns:
            ``True`` after an evaluation until θ changes.
        """
        return self._key is not None and all(torch.equal(k, p) for k, p in zip(self._key, self.parameters, strict=True))

    def __call__(self) -> Tensor:
        """The loss at the current θ, with the parameters' ``.grad`` set (an optimizer closure).

        Returns:
            The detached loss ``−log posterior``.
        """
        if self.is_current():
            for p, g in zip(self.parameters, self._grads, strict=True):
                p.grad = None if g is None else g.clone()
            return self._loss
        for p in self.parameters:
            p.grad = None
        self.evaluations += 1
        if self._evaluation is not None:
            loss = self._evaluated_loss()
        else:
            loss = -self.posterior()
            loss.backward()
        self._key = [p.detach().clone() for p in self.parameters]
        self._grads = [None if p.grad is None else p.grad.detach().clone() for p in self.parameters]
        self._loss = loss.detach()
        return self._loss

    def _evaluated_loss(self) -> Tensor:
        """``−log P`` and ``.grad`` from the posterior's evaluation (value and gradient in one pass)."""
        theta = torch.cat([p.detach().reshape(-1) for p in self.parameters])
        result = self._evaluation(theta)
        grads = self._evaluation.space.unflatten(result.gradient.neg())  # of the loss −log P
        for parameter, grad in zip(self.parameters, grads.values(), strict=True):
            parameter.grad = grad.to(parameter.dtype)
        self.posterior.last_log_likelihood, self.posterior.last_log_prior = result.log_likelihood, result.log_prior
        return -result.log_posterior


def _evaluation_of(posterior: LogPosterior, parameters: list[Tensor]) -> PosteriorEvaluation | None:
    """The posterior's evaluation at a flat θ, when θ is its reward model's parameters and the pieces go apart.

    ``None`` (the module's own forward, in place) when the posterior has a learnable prior or
    likelihood parameter, which the flat θ does not hold, or the optimizer holds another set, and
    for a posterior the evaluation takes whole through autograd (a subclass of ``LogPosterior``
    or a user's hook: its ``forward`` is what the user asked for).
    """
    reward_parameters = [p for p in posterior.reward_model.parameters() if p.requires_grad]
    trainable = [p for p in posterior.parameters() if p.requires_grad]
    same = len(parameters) == len(reward_parameters) and all(
        p is q for p, q in zip(parameters, reward_parameters, strict=False)
    )
    if not same or len(trainable) != len(reward_parameters):
        return None
    evaluation = PosteriorEvaluation(posterior)
    return None if evaluation.generic else evaluation


def add_note(error: BaseException, note: str) -> None:
    """Attach ``note`` to ``error`` (shown under its traceback), keeping its type and message.

    Args:
        error: The exception.
        note: One line of context.
    """
    adder = getattr(error, "add_note", None)
    if callable(adder):
        adder(note)
    else:  # Python 3.10: keep the note where 3.11's traceback would look for it
        error.__notes__ = [*getattr(error, "__notes__", []), note]


def _name_failure(error: Exception, step: int, evaluation: int, *, in_step: bool) -> Exception:
    """``error`` with the fit step and the evaluation attached.

    A plain [`NonFiniteError`][] (a reward or gradient entry that is NaN or infinite) is
    re-raised with them in its message, since the message is what users read; any other error
    keeps its type and object and gets them as a note.
    """
    if in_step:
        where = f"inside optimizer.step (a line-search point) while taking step {step}, evaluation {evaluation}"
    else:
        where = f"at step {step}, evaluation {evaluation}"
    if type(error) is NonFiniteError:
        return NonFiniteError(f"the log posterior is not finite {where}: {error}")
    add_note(error, f"raised {'while evaluating the log posterior ' if not in_step else ''}{where}")
    return error


def _loss_at(objective: Objective, step: int) -> Tensor:
    """Call the objective; failures name the step and the evaluation."""
    try:
        return objective()
    except Exception as error:
        named = _name_failure(error, step, objective.evaluations, in_step=False)
        if named is error:
            raise
        raise named from error


def take_step(optimizer: torch.optim.Optimizer, objective: Objective, step: int) -> None:
    """``optimizer.step(objective)``; an error raised inside names the step and the evaluation.

    Args:
        optimizer: The optimizer.
        objective: Its closure.
        step: The number of the step being taken (1 for the first).
    """
    try:
        optimizer.step(objective)
    except Exception as error:
        named = _name_failure(error, step, objective.evaluations, in_step=True)
        if named is error:
            raise
        raise named from error


def evaluate(objective: Objective, bounds, step: int, elapsed: float) -> StepInfo:
    """Evaluate the objective at the current θ.

    Args:
        objective: The objective.
        bounds (list[tuple[Tensor, Tensor] | None] | None): Per-parameter ``(low, high)`` pairs of the box, or ``None``.
        step: Steps taken so far.
        elapsed: Seconds of fitting so far.

    Returns:
        The [`StepInfo`][] of this point.

    Raises:
        NonFiniteError: The objective or its gradient is not finite; names the step.
    """
    loss = _loss_at(objective, step)
    parameters, posterior = objective.parameters, objective.posterior
    grads = [torch.zeros_like(p) if p.grad is None else p.grad for p in parameters]
    if not torch.isfinite(loss) or not all(bool(torch.isfinite(g).all()) for g in grads):
        bad = "objective" if not torch.isfinite(loss) else "gradient"
        raise NonFiniteError(
            f"the {bad} of the log posterior is not finite at step {step}, evaluation {objective.evaluations} "
            f"(log posterior {-float(loss)}, θ finite: {all(bool(torch.isfinite(p).all()) for p in parameters)})"
        )
    return StepInfo(
        step=step,
        log_posterior=-float(loss),
        log_likelihood=float(posterior.last_log_likelihood),
        log_prior=float(posterior.last_log_prior),
        grad_norm=projected_gradient_norm(parameters, grads, bounds),
        posterior=posterior,
        elapsed=elapsed,
        theta=flat_parameters(posterior.reward_model).detach().clone(),
        cache_info=posterior.likelihood.cache_info(),
    )


def projected_gradient_norm(parameters: list[Tensor], grads: list[Tensor], bounds) -> float:
    """Norm of the ascent direction ``−∇loss`` with the components pushing out of the box removed.

    Args:
        parameters: The trainable parameters.
        grads: The loss gradient of each.
        bounds (list[tuple[Tensor, Tensor] | None] | None): Per-parameter ``(low, high)`` pairs of the box, or ``None``.

    Returns:
        The norm (the plain gradient norm without a box).
    """
    total = 0.0
    for index, (p, g) in enumerate(zip(parameters, grads, strict=True)):
        ascent = -g if bounds is None else feasible_ascent(p, -g, *bounds[index])
        total += float((ascent * ascent).sum())
    return math.sqrt(total)
