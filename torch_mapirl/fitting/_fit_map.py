r"""MAP estimation by (projected) gradient ascent with standard torch optimizers.

The method is in docs/math.md, Algorithm 1: the region cache.
``fit_map`` minimizes ``−log P(R_θ | X)`` with any ``torch.optim`` optimizer (SGD, Adam, LBFGS,
…), projects θ onto the prior's box after every step (exact for a box; docs/math.md, Projection), and stops on a
step limit, on the relative change of the objective, on the projected-gradient norm, on a time
limit, or on any stopping criterion of `_stopping`. The
region cache lives in the likelihood's [`OptimalQ`][torch_mapirl.OptimalQ], so Algorithm 1 is this
loop: every evaluation inside a known optimality region skips the MDP solve.

Long fits checkpoint atomically and resume; because every computation is deterministic on CPU,
an interrupted-and-resumed fit ends bit for bit where the uninterrupted one does.

The parts live in [`torch_mapirl.fitting`][]: the records ([`MAPStatus`][],
[`StepInfo`][], [`MAPResult`][]), the stopping criteria, checkpoints, the memoized
objective and the read-only callbacks; this module puts them together.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import torch

from torch_mapirl._arguments import check_int
from torch_mapirl._caller import warn_at_caller
from torch_mapirl._posterior import LogPosterior, flat_parameters
from torch_mapirl.errors import ArgumentError, ConvergenceWarning, NoMaximumWarning
from torch_mapirl.fitting._callbacks import ReadOnlyCallbacks
from torch_mapirl.fitting._certificate import certify_point
from torch_mapirl.fitting._checkpoint import Checkpointing, FitState
from torch_mapirl.fitting._existence import rises_along_ray
from torch_mapirl.fitting._kinks import KinkProbe, Stationarity
from torch_mapirl.fitting._objective import Objective, evaluate, take_step
from torch_mapirl.fitting._optimizers import (
    make_optimizer,
    parameter_bounds,
    project,
    trainable_parameters,
    warn_if_outside,
)
from torch_mapirl.fitting._projected import LBFGS_DEFAULTS, BoundedLBFGS
from torch_mapirl.fitting._records import MAPResult, MAPStatus, StepInfo
from torch_mapirl.fitting._restarts import check_restarts, fit_restarts, set_theta
from torch_mapirl.fitting._stopping import AnyOf, stopping_rules

__all__ = ["fit_map", "MAPResult", "MAPStatus", "StepInfo", "default_optimizer", "STALL_RTOL"]

#: The certificate's gain tolerance (relative to ``max(1, |f|)``) when ``rtol`` is disabled.
STALL_RTOL = 1e-12


def default_optimizer(parameters, bounds=None) -> torch.optim.Optimizer:
    """L-BFGS with a strong-Wolfe line search, one iteration per ``fit_map`` step.

    With a box (``bounds``, one ``(low, high)`` per parameter) it is
    [`BoundedLBFGS`][torch_mapirl.fitting.BoundedLBFGS]: L-BFGS until a step leaves the box, then
    projected gradient with Armijo backtracking.

    Without a box it is ``torch.optim.LBFGS(parameters, **LBFGS_DEFAULTS)``
    ([`LBFGS_DEFAULTS`][torch_mapirl.fitting.LBFGS_DEFAULTS]).

    Args:
        parameters (Iterable[Tensor]): The parameters to optimize.
        bounds (Sequence[tuple[Tensor, Tensor] | None] | None): One ``(low, high)`` pair per parameter,
            or ``None`` without a box.

    Returns:
        The optimizer.
    """
    if bounds is not None:
        return BoundedLBFGS(parameters, bounds)
    return torch.optim.LBFGS(parameters, **LBFGS_DEFAULTS)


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
    stopping: Callable[[StepInfo], MAPStatus | bool | None] | list | tuple | None = None,
    timeout_sec: float | None = None,
    restarts: int = 1,
    generator: torch.Generator | None = None,
    certify: bool = True,
) -> MAPResult:
    r"""Maximize the log posterior; returns a [`MAPResult`][].

    Args:
        posterior: The objective.
        optimizer: An optimizer over ``posterior``'s parameters, or a factory called with the
            parameters (a class such as ``torch.optim.Adam`` or a ``functools.partial``).
            Default: [`default_optimizer`][] (L-BFGS with strong Wolfe line search, switching
            to projected gradient once a step leaves the prior's box).
        max_steps: Step limit.
        rtol: Stop when ``|f_t − f_{t−1}| ≤ rtol·max(1, |f_t|)``; ``None`` disables.
        gtol: Stop when the projected-gradient norm ≤ gtol; ``None`` disables.
        callback: Called with a [`StepInfo`][] at step 0 and after every step; returning
            ``True`` stops the fit. An object with an ``on_end(result)`` method also gets the
            result (as [`TensorBoardLogger`][torch_mapirl.fitting.TensorBoardLogger] does). A list or tuple of
            callbacks is called in order. Callbacks run under ``torch.no_grad()`` and must not
            change θ (``StepInfo.theta`` is a copy they may use).
        checkpoint: Path of a checkpoint file. If it exists, the fit resumes from it (a fit
            that had converged is only reloaded and measured again, and goes on if its point is
            not certified; one stopped by ``max_steps`` continues when
            ``max_steps`` is now larger, one stopped by ``timeout_sec`` continues); it is
            rewritten atomically every ``checkpoint_every`` steps and at the end.
        checkpoint_every: Steps between checkpoints.
        project: Clamp θ into the prior's box after every step.
        stopping: A stopping criterion (see `_stopping`), or a list or
            tuple of them, asked after the ``rtol``, ``max_steps`` and ``gtol`` rules at every
            point: it returns the [`MAPStatus`][] to stop with, ``True``
            (``STOPPED_BY_CRITERION``), or ``None``/``False`` to go on.
        timeout_sec: Stop with ``MAPStatus.TIMEOUT`` after this many seconds of this call,
            checked after every evaluation; ``None`` disables. With restarts the limit is the
            whole call's: each fit gets what is left, and restarts not reached are not run.
        restarts: Fit this many times — from the current θ, then from ``restarts − 1`` points
            drawn from the prior with ``generator`` — and return the fit with the highest log
            posterior (all of them in ``MAPResult.restarts``; θ is left at the best). Each fit
            gets a fresh optimizer from ``optimizer`` (a factory or ``None``); the best is the
            highest certified fit (the highest of all when none is certified); callbacks see
            every fit's steps (each counted from 0) and ``on_end`` once, with the best result.
            See `torch_mapirl.fitting._restarts`.
        generator: The ``torch.Generator`` (or an int seed) the restarts' starting points are drawn with.
        certify: Certify a converged point (`_kinks`): ``rtol`` and
            ``gtol`` stop the fit only where no probe direction, across the tie-breaks of tied
            actions, raises the log posterior by more than ``rtol·max(1, |f|)``; elsewhere the
            fit takes the probe's better point as a kink step and goes on, and a step that does
            not move θ asks the certificate too. ``False`` is the plain rules (a fit may then
            stop at a tie or a kink, as at an all-tied start θ = 0, and call it converged;
            ``MAPResult.stationarity`` is then ``None``), for comparison only.

    Returns:
        The [`MAPResult`][].

    Raises:
        NonFiniteError: The objective or its gradient is not finite; names the step.
        ArgumentError: Bad arguments, an incompatible checkpoint, or a callback changed θ.

    Any other error raised while evaluating the objective or inside ``optimizer.step`` keeps its
    type and message, with a note naming the step.
    """
    _check_posterior(posterior)
    options = {"max_steps": max_steps, "rtol": rtol, "gtol": gtol, "project": project}
    options.update(stopping=stopping, timeout_sec=timeout_sec, certify=certify)
    if check_restarts(restarts, generator, posterior, checkpoint) > 1:
        if isinstance(optimizer, torch.optim.Optimizer):
            raise ArgumentError("restarts > 1 need a fresh optimizer per fit: pass a factory (a class or partial)")
        return fit_restarts(_fit_once, posterior, optimizer, callback, restarts, generator, options)
    return _fit_once(posterior, optimizer, callback=callback, checkpoint=checkpoint, every=checkpoint_every, **options)


def _check_posterior(posterior) -> None:
    if not isinstance(posterior, LogPosterior):
        raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
    if posterior.prior is None and not getattr(posterior.likelihood, "identified_without_prior", True):
        raise ArgumentError(
            f"{type(posterior.likelihood).__name__} has no maximum likelihood estimate under a flat prior "
            "(prior=None): its value is unchanged when the reward is scaled by any c > 0, so every scaling "
            "of a maximizer maximizes too; give the posterior a prior "
            "(GaussianPrior, LaplacePrior or a UniformPrior box)"
        )


def _fit_once(posterior, optimizer, *, callback, checkpoint=None, every=25, **options) -> MAPResult:
    """One fit from the current θ: the loop with its policies (stopping, certificate, checkpoints)."""
    max_steps = check_int(options["max_steps"], "max_steps", minimum=0)
    every = check_int(every, "checkpoint_every")
    rtol, gtol = options["rtol"], options["gtol"]
    criteria = stopping_rules(
        max_steps=max_steps, rtol=rtol, gtol=gtol, stopping=options["stopping"], timeout_sec=options["timeout_sec"]
    )
    criteria.reset()
    parameters = trainable_parameters(posterior)
    bounds = parameter_bounds(posterior, parameters) if options["project"] else None
    optimizer = default_optimizer(parameters, bounds) if optimizer is None else make_optimizer(optimizer, parameters)
    fit = _Fit(posterior, parameters, bounds, optimizer, callback)
    fit.rtol, fit.gtol, fit.max_steps, fit.certifies = rtol, gtol, max_steps, bool(options["certify"])
    if checkpoint is not None:
        fit.checkpoints = Checkpointing(checkpoint, every, posterior, optimizer)
    state = FitState() if fit.checkpoints is None else fit.checkpoints.resume(max_steps)
    if state.status is not None:  # the checkpointed fit had finished
        reloaded = fit.reload(state)
        if reloaded is not None:
            return reloaded
    return fit.run(state, criteria)


class _Fit:
    """The parts of one ``fit_map`` call and its loop."""

    def __init__(self, posterior: LogPosterior, parameters, bounds, optimizer, callback) -> None:
        self.posterior, self.parameters, self.bounds, self.optimizer = posterior, parameters, bounds, optimizer
        self.objective = Objective(posterior, parameters)
        self.callbacks = ReadOnlyCallbacks.from_argument(callback, self.objective.is_current)
        self.checkpoints: Checkpointing | None = None
        self.rtol: float | None = None
        self.gtol: float | None = None
        self.max_steps = 0
        self.certifies = True
        self.stationarity: Stationarity | None = None

    def reload(self, state: FitState) -> MAPResult | None:
        """The result of a finished checkpointed fit, evaluated and measured again.

        Returns:
            The result, or ``None`` when the file says converged but the point is not certified
            (the file was altered, or written before certificates): ``state`` is then reopened
            and the fit goes on from it.
        """
        project(self.parameters, self.bounds)
        info = evaluate(self.objective, self.bounds, state.step, state.elapsed)
        status = MAPStatus(state.status)
        if self.certifies:
            self.stationarity = self._measure(info, status, state)
            if status.converged and not self.stationarity.certified:
                state.status, self.stationarity = None, None
                return None
        return self._finish(info, state, status)

    def run(self, state: FitState, criteria: AnyOf) -> MAPResult:
        """Step until a callback or a criterion stops the fit; checkpoint on the way and at the end.

        A converged status is only accepted at a certified point (`_kinks`);
        otherwise the certificate's better point is taken as a kink step and the fit goes on.
        """
        started = time.perf_counter() - state.elapsed
        info, status = self._start(state, criteria)
        while True:
            if status is None:
                info, status = self._advance(state, started, criteria)
            if not self.certifies or not (status.converged or status == MAPStatus.STALLED):
                break
            probe = self._certify(info, state)
            if probe.theta is None or state.step >= self.max_steps:
                self.stationarity = probe.stationarity
                if probe.theta is not None:
                    status = MAPStatus.MAX_STEPS  # a higher point exists but no step is left: not converged
                elif status == MAPStatus.STALLED:
                    status = self._stall_status(info)
                break
            info = self._kink_step(state, started, probe)
            status = self._notify(info) or criteria(info)
        if self.stationarity is None and self.certifies:
            self.stationarity = self._measure(info, status, state)
        status = self._check_existence(status)
        state.elapsed, state.status = time.perf_counter() - started, status.value
        if self.checkpoints is not None:
            self.checkpoints.at_end(state)
        return self._finish(info, state, status)

    def _start(self, state: FitState, criteria: AnyOf) -> tuple[StepInfo, MAPStatus | None]:
        """The starting (or resumed) point: projected, evaluated, shown to the callbacks and criteria."""
        if state.step == 0:
            warn_if_outside(self.parameters, self.bounds)
            project(self.parameters, self.bounds)
        info = evaluate(self.objective, self.bounds, state.step, state.elapsed)
        if not state.history:
            state.history.append(info.log_posterior)
        status = self._notify(info) if state.step == 0 else None
        return info, (criteria(info) if status is None else status)

    def _advance(self, state: FitState, started: float, criteria: AnyOf):
        """Optimizer steps until a callback or criterion stops them, or a step leaves θ where it was."""
        while True:
            info, moved = self._step(state, started)
            status = self._notify(info) or criteria(info)
            if status is None and not moved and self.certifies and self._converges():
                status = MAPStatus.STALLED  # the optimizer found no ascent: ask the certificate
            if status is not None:
                return info, status
            if self.checkpoints is not None:
                self.checkpoints.after_step(state, info.elapsed)

    def _step(self, state: FitState, started: float) -> tuple[StepInfo, bool]:
        """One optimizer step, the projection, and the evaluation of the new point; and whether θ moved."""
        before = flat_parameters(self.posterior.reward_model).detach().clone()
        take_step(self.optimizer, self.objective, state.step + 1)
        project(self.parameters, self.bounds)
        length = float((flat_parameters(self.posterior.reward_model).detach() - before).norm())
        return self._record(state, started, length), length > 0.0

    def _certify(self, info: StepInfo, state: FitState) -> KinkProbe:
        """The stationarity certificate of the current point; θ is left where it was."""
        return certify_point(self.objective, self.bounds, info, state, rtol=self._certificate_rtol())

    def _measure(self, info: StepInfo, status: MAPStatus, state: FitState) -> Stationarity:
        """The measures of a fit stopped for another reason: the certificate, or after a timeout only the gradient."""
        if status != MAPStatus.TIMEOUT:
            return self._certify(info, state).stationarity
        return Stationarity.of_gradient(info.grad_norm, self._certificate_rtol() * max(1.0, abs(info.log_posterior)))

    def _certificate_rtol(self) -> float:
        return STALL_RTOL if self.rtol is None else self.rtol

    def _kink_step(self, state: FitState, started: float, probe: KinkProbe) -> StepInfo:
        """Move to the certificate's better point as one step.

        L-BFGS keeps its curvature pairs: BFGS copes with nonsmooth functions (Lewis & Overton,
        *Nonsmooth optimization via quasi-Newton methods*, Math. Program. 141, 2013), and
        measured on the five benchmark cells, clearing them after each kink step cost 1.5× the
        plain fit's time and reached lower log posteriors than keeping them (1.25×).
        """
        length = float((probe.theta - flat_parameters(self.posterior.reward_model).detach()).norm())
        set_theta(self.parameters, probe.theta)
        state.kink_steps += 1
        return self._record(state, started, length)

    def _record(self, state: FitState, started: float, length: float) -> StepInfo:
        """Count a step of ``length`` (remembered when it moved θ), evaluate the new point, extend the history."""
        if length > 0.0:
            state.last_step = length
        state.step += 1
        info = evaluate(self.objective, self.bounds, state.step, time.perf_counter() - started)
        state.history.append(info.log_posterior)
        return info

    def _converges(self) -> bool:
        """Whether a convergence rule is on (with both off, a fit runs to its step or time limit)."""
        return self.rtol is not None or self.gtol is not None

    def _stall_status(self, info: StepInfo) -> MAPStatus:
        """A stalled fit that the certificate found stationary: converged if a rule allows, else STALLED."""
        if self.rtol is not None:
            return MAPStatus.CONVERGED_RTOL
        if self.gtol is not None and self.stationarity.hull_norm <= self.gtol:
            return MAPStatus.CONVERGED_GTOL
        warn_at_caller(
            f"fit_map stalled at step {info.step}: the optimizer found no ascent and neither did the stationarity "
            f"certificate, but gtol={self.gtol} is not met ({self.stationarity.describe()}); status is STALLED",
            ConvergenceWarning,
        )
        return MAPStatus.STALLED

    def _check_existence(self, status: MAPStatus) -> MAPStatus:
        """``NO_MAXIMUM`` (with a warning) when a flat-prior fit stopped on a ray that still rises."""
        settled = (MAPStatus.CONVERGED_RTOL, MAPStatus.CONVERGED_GTOL, MAPStatus.MAX_STEPS)
        if self.posterior.prior is not None or status not in settled:
            return status
        if not rises_along_ray(self.posterior, self.parameters):
            return status
        warn_at_caller(
            f"fit_map stopped ({status.value}) with a flat prior where the log posterior still rises along "
            "θ → 2θ → 4θ: θ is running off to infinity and no finite MAP exists; status is NO_MAXIMUM. "
            "Use a proper prior (GaussianPrior, LaplacePrior, or a box)",
            NoMaximumWarning,
        )
        return MAPStatus.NO_MAXIMUM

    def _notify(self, info: StepInfo) -> MAPStatus | None:
        """Call the callbacks; ``STOPPED_BY_CALLBACK`` if one asked to stop."""
        if self.callbacks is not None and self.callbacks(info):
            return MAPStatus.STOPPED_BY_CALLBACK
        return None

    def _finish(self, info: StepInfo, state: FitState, status: MAPStatus) -> MAPResult:
        result = MAPResult(
            weight=flat_parameters(self.posterior.reward_model).detach().clone(),
            log_posterior=info.log_posterior,
            log_likelihood=info.log_likelihood,
            log_prior=info.log_prior,
            steps=state.step,
            status=status,
            runtime=state.elapsed,
            solver=info.cache_info,
            history=list(state.history),
            stationarity=self.stationarity,
            kink_steps=state.kink_steps,
        )
        if self.callbacks is not None:
            self.callbacks.on_end(result)
        return result
