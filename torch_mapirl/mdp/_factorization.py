"""The interface of every linear-solve backend: a factorization of ``I − γT^π`` that solves, plain or transposed."""

from __future__ import annotations

import abc
import math

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError, SolverError

__all__ = ["Factorization"]


class Factorization(abc.ABC):
    """A reusable solver for one square system ``A x = b`` (and ``Aᵀ x = b``)."""

    size: int
    dtype: torch.dtype
    device: torch.device

    @abc.abstractmethod
    def solve(self, rhs: Tensor, *, transpose: bool = False) -> Tensor:
        """Solve ``A x = rhs`` (or ``Aᵀ x = rhs``).

        Args:
            rhs: ``(n,)`` or ``(n, k)`` right-hand side(s) on the factorization's device.
            transpose: Solve with ``Aᵀ`` instead of ``A``.

        Returns:
            ``x`` with the shape, dtype and device of ``rhs``.

        Raises:
            SolverError: The solution is not finite (singular or ill-posed system).
        """

    @property
    def nbytes(self) -> int:
        """Memory held by the factors (bytes), what a cache of factorizations budgets with."""
        return 0

    def _check_rhs(self, rhs: Tensor) -> None:
        if rhs.shape[0] != self.size or rhs.dim() not in (1, 2):
            raise ArgumentError(f"rhs must have shape ({self.size},) or ({self.size}, k); got {tuple(rhs.shape)}")


def _finite(x: Tensor, backend: str) -> Tensor:
    # One reduction on the hot path: NaN and ±inf propagate through a sum, cheaper than
    # isfinite().all(). A sum of large finite entries may overflow alone, so confirm first.
    if not math.isfinite(float(x.sum())) and not bool(torch.isfinite(x).all()):
        raise SolverError(
            f"{backend} solve produced non-finite values: the system is singular, or its solution "
            "overflows the dtype (values grow to about max|rhs|/(1−γ))"
        )
    return x
