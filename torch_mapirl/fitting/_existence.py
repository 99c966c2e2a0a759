r"""Whether a fit under a flat prior found a maximum or is running off to infinity.

Without a prior nothing bounds θ: a Boltzmann likelihood whose demonstrations some reward
explains perfectly tends to 0 from below as the reward grows, so its gradient vanishes and a
fit "converges" at an arbitrary large θ; MaxEnt's objective can grow without bound. Such a θ
is not a MAP. [`rises_along_ray`][] detects it after the fit stops: at a true maximum the
objective cannot keep rising along the ray θ → 2θ → 4θ.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_mapirl._posterior import LogPosterior

__all__ = ["rises_along_ray", "RAY_SCALES"]

#: The points of the ray ``k·θ`` probed after a flat-prior fit stops.
RAY_SCALES = (2.0, 4.0)


@torch.no_grad()
def rises_along_ray(posterior: LogPosterior, parameters: list[Tensor]) -> bool:
    """Whether ``f(θ) ≤ f(2θ) ≤ f(4θ)`` for the log posterior ``f``: no finite maximum on this ray.

    Equality counts: a log-likelihood at its supremum 0 (data every reward of a growing scale
    explains better, until ``log π`` rounds to 0) and a direction the objective does not change
    along both leave no unique finite maximum. At a true maximum ``f(2θ) < f(θ)``. θ is restored
    bit for bit afterwards.

    Args:
        posterior: The fitted posterior.
        parameters: Its trainable parameters (θ).

    Returns:
        ``False`` at θ = 0 or where the objective is not finite along the ray.
    """
    saved = [p.detach().clone() for p in parameters]
    if all(not bool(p.any()) for p in saved):
        return False
    try:
        values = [float(posterior())]
        for scale in RAY_SCALES:
            for p, original in zip(parameters, saved, strict=True):
                p.copy_(original * scale)
            values.append(float(posterior()))
    finally:
        for p, original in zip(parameters, saved, strict=True):
            p.copy_(original)
    # Python floats, not torch.tensor(values): under a float32 default dtype 1e107 would turn inf
    finite = all(math.isfinite(v) for v in values)
    return finite and all(b >= a for a, b in zip(values, values[1:], strict=False))
