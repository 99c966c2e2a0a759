r"""The stationarity certificate of a [`fit_map`][torch_mapirl.fit_map] point, on the fit's own objective.

`certify` works on flat vectors; this module hands it the
fit's memoized objective as ``θ ↦ (log posterior, gradient)``, the box as flat bounds, the
step number as the seed of its samples and the last step's length as its first trial step,
and puts θ back where it was.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_mapirl._posterior import flat_parameters
from torch_mapirl.fitting._checkpoint import FitState
from torch_mapirl.fitting._kinks import KinkProbe, certify
from torch_mapirl.fitting._objective import Objective
from torch_mapirl.fitting._records import StepInfo
from torch_mapirl.fitting._restarts import set_theta

__all__ = ["certify_point"]


def certify_point(objective: Objective, bounds, info: StepInfo, state: FitState, *, rtol: float) -> KinkProbe:
    """Certify the fit's current θ, or find a higher point (θ is restored either way).

    Args:
        objective: The fit's memoized objective (``−log posterior``).
        bounds (list[tuple[Tensor, Tensor]] | None): Per-parameter ``(low, high)`` of the box, or ``None``.
        info: The current point's [`StepInfo`][].
        state: The fit's state (its step seeds the samples; its last step length sets the first trial).
        rtol: The gain tolerance, relative to ``max(1, |log posterior|)``.

    Returns:
        The `KinkProbe`.
    """
    parameters = objective.parameters
    theta = flat_parameters(objective.posterior.reward_model).detach().clone()

    def value_and_gradient(point: Tensor) -> tuple[float, Tensor]:
        set_theta(parameters, point)
        value = -float(objective())
        grads = [torch.zeros_like(p) if p.grad is None else p.grad for p in parameters]
        return (value if math.isfinite(value) else -math.inf), -torch.cat([g.reshape(-1) for g in grads])

    _, gradient = value_and_gradient(theta)  # memoized: the point was just evaluated
    flat = None
    if bounds is not None:
        flat = (torch.cat([low.reshape(-1) for low, _ in bounds]), torch.cat([high.reshape(-1) for _, high in bounds]))
    try:
        return certify(
            value_and_gradient,
            theta,
            info.log_posterior,
            gradient,
            rtol=rtol,
            bounds=flat,
            seed=state.step,
            step_hint=state.last_step,
        )
    finally:
        set_theta(parameters, theta)
