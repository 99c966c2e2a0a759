r"""The two forms of a Laplace approximation's precision over its free coordinates.

* [`DensePrecision`][]: ``P`` as a matrix and the Cholesky factor of ``Σ = P^{-1}``, ``O(f²)``
  memory, ``O(f³)`` to make.
* [`LowRankPrecision`][]: ``P = diag(D) + F Fᵀ`` with ``F`` of ``m`` columns, kept as that. The
  Boltzmann likelihood's Hessian has rank at most ``S·A`` (one column per state-action pair of
  the reward), so with a Gaussian prior over ``f ≫ S·A`` features (a neural reward's weights,
  thousands of features on a small MDP) this is the whole matrix at ``O(f·m)`` memory. Woodbury
  gives everything the approximation needs from the ``m × m`` capacitance ``K = I + Fᵀ D^{-1} F``:

  ``Σ = D^{-1} − A K^{-1} Aᵀ`` with ``A = D^{-1} F``, its diagonal ``1/D − rowsum((A L_K^{-ᵀ})²)``,
  and draws ``x = Σ y`` of ``y = D^{1/2} ε₁ + F ε₂ ~ N(0, P)``, whose covariance is ``Σ P Σ = Σ``.

  The dense matrices (``precision``, ``covariance``, ``scale_tril``) are made only when asked for.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["DensePrecision", "LowRankPrecision"]


class DensePrecision:
    """``P`` as a matrix, with the lower Cholesky factor of ``Σ = P^{-1}``.

    Args:
        precision: ``(f, f)`` positive definite.
        scale_tril: ``(f, f)`` lower factor ``L`` with ``L Lᵀ = P^{-1}``.
    """

    def __init__(self, precision: Tensor, scale_tril: Tensor) -> None:
        self.precision, self.scale_tril = precision, scale_tril
        self.size = int(precision.shape[0])

    def covariance(self) -> Tensor:
        """``(f, f)`` ``Σ``."""
        return self.scale_tril @ self.scale_tril.T

    def variances(self) -> Tensor:
        """``(f,)`` the diagonal of ``Σ``."""
        return self.scale_tril.pow(2).sum(-1)

    def draw(self, count: int, generator: torch.Generator | None) -> Tensor:
        """``(count, f)`` draws of ``N(0, Σ)``."""
        z = torch.randn(count, self.size, generator=generator, dtype=self.precision.dtype)
        return z @ self.scale_tril.T


class LowRankPrecision:
    """``P = diag(D) + F Fᵀ``, kept factored (see the module docstring).

    Args:
        diagonal: ``(f,)`` ``D > 0`` (the prior's precision per coordinate).
        factor: ``(f, m)`` ``F`` (the likelihood's ``−∇² = F Fᵀ``).
    """

    def __init__(self, diagonal: Tensor, factor: Tensor) -> None:
        self.diagonal, self.factor = diagonal, factor
        self.size, self.rank = int(factor.shape[0]), int(factor.shape[1])
        self.scaled = factor / diagonal[:, None]  # A = D^{-1} F
        capacitance = torch.eye(self.rank, dtype=factor.dtype, device=factor.device) + factor.T @ self.scaled
        self.capacitance_factor = torch.linalg.cholesky((capacitance + capacitance.T) / 2)
        self._dense_factor: Tensor | None = None

    @property
    def precision(self) -> Tensor:
        """``(f, f)`` ``diag(D) + F Fᵀ``, made on demand."""
        return torch.diag(self.diagonal) + self.factor @ self.factor.T

    @property
    def scale_tril(self) -> Tensor:
        """``(f, f)`` the lower Cholesky factor of ``Σ``, made on demand (once)."""
        if self._dense_factor is None:
            covariance = self.covariance()
            self._dense_factor = torch.linalg.cholesky((covariance + covariance.T) / 2)
        return self._dense_factor

    def _solve_capacitance(self, right: Tensor) -> Tensor:
        return torch.cholesky_solve(right, self.capacitance_factor)

    def covariance(self) -> Tensor:
        """``(f, f)`` ``Σ = D^{-1} − A K^{-1} Aᵀ``, made on demand."""
        return torch.diag(1.0 / self.diagonal) - self.scaled @ self._solve_capacitance(self.scaled.T)

    def variances(self) -> Tensor:
        """``(f,)`` the diagonal of ``Σ`` in ``O(f·m²)``."""
        whitened = torch.linalg.solve_triangular(self.capacitance_factor, self.scaled.T, upper=False)  # L_K^{-1} Aᵀ
        return 1.0 / self.diagonal - whitened.pow(2).sum(0)

    def draw(self, count: int, generator: torch.Generator | None) -> Tensor:
        """``(count, f)`` draws of ``N(0, Σ)``: ``Σ y`` for ``y ~ N(0, P)``, in ``O(count·f·m)``."""
        dtype = self.factor.dtype
        first = torch.randn(count, self.size, generator=generator, dtype=dtype)
        second = torch.randn(count, self.rank, generator=generator, dtype=dtype)
        y = first * self.diagonal.sqrt() + second @ self.factor.T
        correction = self._solve_capacitance(self.scaled.T @ y.T).T @ self.scaled.T
        return y / self.diagonal - correction
