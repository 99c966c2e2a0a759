"""Sampling a normal distribution truncated to a box, by rejection or by clipping (docs/math.md, Truncation).

The paper draws true weights from a zero-mean Gaussian with |w_i| ≤ 1; the authors' code
clips (``max(lb, min(ub, mu + sigma*randn))``), which piles mass on the bounds. Rejection
keeps the exact truncated density and is the default.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError

__all__ = ["sample_truncated_normal", "truncate"]

TRUNCATION_MODES = ("reject", "clip")


def sample_truncated_normal(
    shape: tuple[int, ...],
    loc: Tensor | float,
    scale: Tensor | float,
    low: Tensor | float,
    high: Tensor | float,
    *,
    generator: torch.Generator | None = None,
    mode: str = "reject",
    dtype: torch.dtype = torch.float64,
    max_rounds: int = 1000,
) -> Tensor:
    """Draw ``N(loc, scale²)`` samples restricted to ``[low, high]``.

    Args:
        shape: Output shape; ``loc``/``scale``/``low``/``high`` broadcast against it.
        loc: Mean.
        scale: Standard deviation (> 0).
        low: Lower bound.
        high: Upper bound (> low).
        generator: Source of randomness; same generator state, same samples.
        mode: ``"reject"`` (redraw out-of-box entries) or ``"clip"`` (the authors' code).
        dtype: Floating dtype of the result.
        max_rounds: Rejection rounds before giving up.

    Returns:
        A tensor of ``shape``.

    Raises:
        ArgumentError: Bad mode, ``scale <= 0``, ``low >= high``, or rejection cannot finish
            (the box holds almost no mass).
    """
    if mode not in TRUNCATION_MODES:
        raise ArgumentError(f"mode must be one of {TRUNCATION_MODES}; got {mode!r}")
    device = generator.device if generator is not None else None
    params = [torch.as_tensor(x, dtype=dtype, device=device) for x in (loc, scale, low, high)]
    loc, scale, low, high = (p.expand(shape) for p in params)
    if bool((scale <= 0).any()):
        raise ArgumentError(f"scale must be > 0; got min {scale.min().item()}")
    if bool((low >= high).any()):
        raise ArgumentError("low must be < high in every coordinate")

    def normal() -> Tensor:
        return loc + scale * torch.randn(shape, generator=generator, dtype=dtype, device=device)

    return truncate(normal, low, high, mode=mode, max_rounds=max_rounds)


def truncate(draw, low: Tensor, high: Tensor, *, mode: str = "reject", max_rounds: int = 1000) -> Tensor:
    """Restrict samples from ``draw()`` to ``[low, high]``: redraw entries outside, or clip them.

    Args:
        draw (Callable[[], Tensor]): Callable returning a fresh sample of the full shape.
        low: Lower bounds (broadcast against the sample).
        high: Upper bounds.
        mode: ``"reject"`` or ``"clip"``.
        max_rounds: Rejection rounds before giving up.

    Raises:
        ArgumentError: Bad mode, or rejection cannot finish (the box holds almost no mass).
    """
    if mode not in TRUNCATION_MODES:
        raise ArgumentError(f"mode must be one of {TRUNCATION_MODES}; got {mode!r}")
    sample = draw()
    if mode == "clip":
        return torch.maximum(low, torch.minimum(high, sample))
    for _ in range(max_rounds):
        outside = (sample < low) | (sample > high)
        if not bool(outside.any()):
            return sample
        sample = torch.where(outside, draw(), sample)
    raise ArgumentError(
        f"rejection sampling did not finish in {max_rounds} rounds: the box holds too little "
        "mass; use mode='clip' or widen the bounds"
    )
