r"""The point of smallest norm in the convex hull of a few vectors: gradient sampling's direction.

For gradients ``g_1, …, g_m`` sampled near a kink, the minimum-norm element of their convex hull
is the steepest-ascent direction of the neighbourhood (Burke, Lewis & Overton 2005), and its norm
the ε-stationarity measure. It is a small quadratic program over the simplex, solved with
SciPy's SLSQP (a well-kept routine; ``m`` is at most a few dozen).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import minimize
from torch import Tensor

__all__ = ["min_norm_element"]


def min_norm_element(gradients: Tensor) -> Tensor:
    r"""The point of smallest norm in the convex hull of the rows of ``gradients``.

    Solves ``min ‖Gᵀλ‖²`` over the simplex ``λ ≥ 0, Σλ = 1`` (SLSQP, a few dozen rows at most).

    Args:
        gradients: ``(m, d)`` rows.

    Returns:
        ``(d,)`` the minimum-norm element (the row itself for ``m = 1``).
    """
    if gradients.shape[0] == 1:
        return gradients[0].clone()
    rows = gradients.detach().cpu().double().numpy()
    scale = float(np.abs(rows).max()) or 1.0
    scaled = rows / scale  # well-conditioned for SLSQP whatever the gradients' magnitude
    gram = scaled @ scaled.T
    count = rows.shape[0]
    start = np.full(count, 1.0 / count)
    solution = minimize(
        lambda lam: float(lam @ gram @ lam),
        start,
        jac=lambda lam: 2.0 * gram @ lam,
        bounds=[(0.0, 1.0)] * count,
        constraints=[{"type": "eq", "fun": lambda lam: lam.sum() - 1.0, "jac": lambda lam: np.ones_like(lam)}],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 200},
    )
    weights = np.clip(solution.x, 0.0, None)
    weights = weights / weights.sum()
    best_row = int(np.argmin((scaled * scaled).sum(1)))
    if float(weights @ gram @ weights) > float(gram[best_row, best_row]):  # never worse than one row
        weights = np.eye(count)[best_row]
    return torch.as_tensor(weights, dtype=gradients.dtype, device=gradients.device) @ gradients
