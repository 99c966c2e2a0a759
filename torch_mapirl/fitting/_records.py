r"""The records of a MAP fit: why it stopped, what callbacks see after each step, and the outcome.

[`fit_map`][torch_mapirl.fit_map] returns a [`MAPResult`][] whose ``status`` is a
[`MAPStatus`][]; its callbacks and stopping criteria receive a [`StepInfo`][] for the
starting point and for the point after every step. ``torch_mapirl.fitting._fit_map`` re-exports all three.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from torch import Tensor

from torch_mapirl._posterior import LogPosterior
from torch_mapirl.fitting._kinks import Stationarity
from torch_mapirl.qstar import CacheInfo

__all__ = ["MAPStatus", "StepInfo", "MAPResult"]


class MAPStatus(str, enum.Enum):
    """Why a fit stopped.

    Attributes:
        CONVERGED_RTOL: The relative change of the objective fell to ``rtol``.
        CONVERGED_GTOL: The projected-gradient norm fell to ``gtol``.
        MAX_STEPS: The step limit was reached.
        STOPPED_BY_CALLBACK: A callback returned ``True``.
        STOPPED_BY_CRITERION: A user stopping criterion returned ``True``.
        TIMEOUT: The fit ran out of its ``timeout_sec`` seconds.
        NO_MAXIMUM: Under a flat prior (``prior=None``) the fit stopped where the objective still
            rises along the ray θ → 2θ → 4θ: θ is running off to infinity and no finite MAP
            exists (a Boltzmann likelihood saturates, MaxEnt's grows without bound). Use a
            proper prior (Gaussian, Laplace, or a box).
        STALLED: The optimizer stopped moving (its line search found no ascent) and no probe of
            the stationarity certificate found any either, but the ``gtol`` rule is not met and
            ``rtol`` is disabled; ``MAPResult.stationarity`` gives the measures.

    A fit reports ``CONVERGED_RTOL`` or ``CONVERGED_GTOL`` only at a point its certificate
    (`_kinks`) found stationary: the rule fired *and* no probe
    direction, across the tie-breaks of tied actions, raises the log posterior further.
    """

    CONVERGED_RTOL = "converged_rtol"
    CONVERGED_GTOL = "converged_gtol"
    MAX_STEPS = "max_steps"
    STOPPED_BY_CALLBACK = "stopped_by_callback"
    STOPPED_BY_CRITERION = "stopped_by_criterion"
    TIMEOUT = "timeout"
    NO_MAXIMUM = "no_maximum"
    STALLED = "stalled"

    @property
    def converged(self) -> bool:
        """Whether this status says the fit ended at a (certified) maximum."""
        return self in (MAPStatus.CONVERGED_RTOL, MAPStatus.CONVERGED_GTOL)


@dataclass(frozen=True)
class StepInfo:
    """What a callback or stopping criterion sees after each step (step 0 is the starting point).

    Attributes:
        step: Steps taken so far.
        log_posterior: Objective at the current θ.
        log_likelihood: Its likelihood term.
        log_prior: Its prior term.
        grad_norm: Norm of the projected gradient of the log posterior.
        posterior: The [`LogPosterior`][] being fitted, live. Callbacks run under
            ``torch.no_grad()`` and must not change θ: [`fit_map`][torch_mapirl.fit_map] raises an
            [`ArgumentError`][torch_mapirl.errors.ArgumentError] naming the callback if one does.
        elapsed: Seconds of fitting so far (across resumes).
        theta: A detached copy of θ at this step (the reward model's trainable parameters,
            flattened); a callback may keep or change it freely.
        cache_info: The likelihood's region-cache counters at this step, a snapshot
            ([`CacheInfo`][torch_mapirl.qstar.CacheInfo]; ``None`` if it needs no ``Q*``): later
            evaluations, such as the certificate's probes after the last step, do not change it.
    """

    step: int
    log_posterior: float
    log_likelihood: float
    log_prior: float
    grad_norm: float
    posterior: LogPosterior
    elapsed: float
    theta: Tensor
    cache_info: CacheInfo | None = None


@dataclass
class MAPResult:
    """The outcome of [`fit_map`][torch_mapirl.fit_map].

    Attributes:
        weight: θ at the end (the reward model's parameters, flattened; ``w`` for a
            [`LinearReward`][torch_mapirl.LinearReward]).
        log_posterior: Final objective.
        log_likelihood: Its likelihood term.
        log_prior: Its prior term.
        steps: Optimizer steps taken.
        status: Why it stopped.
        runtime: Seconds spent fitting (across resumes).
        solver: Region-cache counters at the end (``None`` if the likelihood needs no ``Q*``).
        history: Log posterior after every step, starting with the initial point.
        restarts: With ``fit_map(..., restarts=k)``, the ``k`` fits in the order they ran (the
            first from the given θ, the others from the prior's draws); this result is the best
            of them. Empty for a single fit.
        stationarity: The stationarity measures at the end point
            (`Stationarity`): whether it is certified, the
            largest directional derivative found, the projected-gradient and sampled-hull
            norms. Computed for every status but ``TIMEOUT`` (which only measures the gradient).
        kink_steps: Steps (counted in ``steps``) that the certificate took off a kink or a tie
            where the optimizer had stalled.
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
    restarts: list[MAPResult] = field(default_factory=list)
    stationarity: Stationarity | None = None
    kink_steps: int = 0

    @property
    def certified(self) -> bool:
        """Whether the end point is certified stationary (``stationarity.certified``)."""
        return self.stationarity is not None and self.stationarity.certified
