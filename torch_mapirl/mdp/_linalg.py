r"""Linear-solve backends for policy evaluation and the adjoint (docs/math.md, Bellman equations and policy evaluation).

Policy evaluation solves ``(I − γT^π) V = R^π`` and the adjoint of Theorem 3 solves
``(I − γT^π)ᵀ y = b``. Both use one [`Factorization`][] of ``I − γT^π``, an object that
later code (the region cache) keeps and solves with, plain or transposed:

* [`DenseLU`][] — ``torch.linalg.lu_factor``; any device.
* [`SparseLU`][] — scipy's SuperLU on CPU (torch has no CPU sparse factorization). For
  ``I − γT^π`` the matrix is row diagonally dominant, so SuperLU runs without pivoting in
  symmetric mode with a minimum-degree ordering of ``Aᵀ + A``; on the 316×316 gridworld
  (10⁵ states) this is ~2× faster than the default COLAMD and has half the fill.
* [`IterativeSolver`][] — Jacobi-preconditioned BiCGSTAB on torch sparse tensors, for
  devices without a sparse factorization (CUDA). It holds no factors, only the matrix.

A dense inverse is never formed.
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError, ConvergenceWarning, SolverError
from torch_mapirl.mdp import _csr as csr
from torch_mapirl.mdp._factorization import Factorization, _finite
from torch_mapirl.mdp._sparse_lu import PermutedFactorization, SharedOrdering, SparseLU

__all__ = [
    "Factorization",
    "DenseLU",
    "SparseLU",
    "IterativeSolver",
    "PermutedFactorization",
    "SharedOrdering",
    "factorize",
    "BACKENDS",
]

BACKENDS = ("auto", "dense", "sparse_lu", "iterative")

# Largest system that ``auto`` densifies on an accelerator rather than iterate.
_DENSE_ON_DEVICE_LIMIT = 8192


class DenseLU(Factorization):
    """LU with partial pivoting of a dense matrix (``torch.linalg.lu_factor``)."""

    def __init__(self, matrix: Tensor) -> None:
        self.size = int(matrix.shape[0])
        self.dtype, self.device = matrix.dtype, matrix.device
        self._lu, self._pivots, info = torch.linalg.lu_factor_ex(matrix)
        if int(info) != 0:
            raise SolverError(f"dense LU failed: U[{int(info) - 1}, {int(info) - 1}] is exactly zero")

    @property
    def nbytes(self) -> int:
        """The packed ``LU`` matrix and its pivots."""
        return self._lu.nbytes + self._pivots.nbytes

    def solve(self, rhs: Tensor, *, transpose: bool = False) -> Tensor:
        """Solve as [`Factorization.solve`][], with ``torch.linalg.lu_solve``."""
        self._check_rhs(rhs)
        column = rhs.dim() == 1
        x = torch.linalg.lu_solve(self._lu, self._pivots, rhs[:, None] if column else rhs, adjoint=transpose)
        return _finite(x[:, 0] if column else x, "dense LU")


class IterativeSolver(Factorization):
    """Jacobi-preconditioned BiCGSTAB for a sparse (or dense) matrix on any device.

    Args:
        matrix: Square CSR or dense tensor.
        rtol: Relative residual ``‖b − A x‖ ≤ rtol·‖b‖`` at which a column is accepted.
        max_iterations: Cap on BiCGSTAB iterations per solve.
    """

    def __init__(self, matrix: Tensor, *, rtol: float | None = None, max_iterations: int = 10_000) -> None:
        self.size = int(matrix.shape[0])
        self.dtype, self.device = matrix.dtype, matrix.device
        self._matrix = matrix
        self._matrix_t: Tensor | None = None
        self.rtol = rtol if rtol is not None else (1e-12 if matrix.dtype == torch.float64 else 1e-6)
        self.max_iterations = max_iterations
        if matrix.layout == torch.sparse_csr:
            diag = torch.zeros(self.size, dtype=self.dtype, device=self.device)
            rows = csr.row_indices(matrix)
            on_diag = rows == matrix.col_indices().to(torch.int64)
            diag.index_add_(0, rows[on_diag], matrix.values()[on_diag])
        else:
            diag = matrix.diagonal().clone()
        if (diag == 0).any():
            raise SolverError("IterativeSolver needs a zero-free diagonal (Jacobi preconditioner)")
        self._inv_diag = 1.0 / diag
        self.last_iterations = 0

    @property
    def nbytes(self) -> int:
        """The matrix it keeps (and its transpose once made) and the inverse diagonal."""
        held = [self._matrix] + ([self._matrix_t] if self._matrix_t is not None else [])
        total = self._inv_diag.nbytes
        for m in held:
            parts = (m.values(), m.col_indices(), m.crow_indices()) if m.layout == torch.sparse_csr else (m,)
            total += sum(t.nbytes for t in parts)
        return total

    def _transposed(self) -> Tensor:
        if self._matrix_t is None:
            m = self._matrix
            self._matrix_t = csr.transpose(m) if m.layout == torch.sparse_csr else m.t()
        return self._matrix_t

    def solve(self, rhs: Tensor, *, transpose: bool = False, initial: Tensor | None = None) -> Tensor:
        """Solve as [`Factorization.solve`][]; ``initial`` is an optional starting guess."""
        self._check_rhs(rhs)
        matrix = self._transposed() if transpose else self._matrix
        column = rhs.dim() == 1
        b = rhs[:, None] if column else rhs
        x0 = None if initial is None else (initial[:, None] if column else initial)
        x = _bicgstab(matrix, b, self._inv_diag[:, None], x0, self.rtol, self.max_iterations, self)
        return _finite(x[:, 0] if column else x, "BiCGSTAB")


def _bicgstab(matrix, b, inv_diag, x0, rtol, max_iterations, owner) -> Tensor:
    """Right-preconditioned BiCGSTAB, vectorized over the columns of ``b``."""
    x = torch.zeros_like(b) if x0 is None else x0.clone()
    r = b - matrix @ x if x0 is not None else b.clone()
    r_hat = r.clone()
    b_norm = torch.linalg.vector_norm(b, dim=0).clamp_min(torch.finfo(b.dtype).tiny)
    rho = alpha = omega = torch.ones(b.shape[1], dtype=b.dtype, device=b.device)
    v = p = torch.zeros_like(b)
    tiny = torch.finfo(b.dtype).tiny
    for iteration in range(1, max_iterations + 1):
        if bool((torch.linalg.vector_norm(r, dim=0) <= rtol * b_norm).all()):
            owner.last_iterations = iteration - 1
            return x
        rho_new = (r_hat * r).sum(0)
        beta = (rho_new / _nonzero(rho, tiny)) * (alpha / _nonzero(omega, tiny))
        p = r + beta * (p - omega * v)
        p_hat = inv_diag * p
        v = matrix @ p_hat
        alpha = rho_new / _nonzero((r_hat * v).sum(0), tiny)
        s = r - alpha * v
        s_hat = inv_diag * s
        t = matrix @ s_hat
        omega = (t * s).sum(0) / _nonzero((t * t).sum(0), tiny)
        x = x + alpha * p_hat + omega * s_hat
        r = s - omega * t
        rho = rho_new
    owner.last_iterations = max_iterations
    warnings.warn(
        f"BiCGSTAB reached max_iterations={max_iterations} before rtol={rtol:g}",
        ConvergenceWarning,
        stacklevel=3,
    )
    return x


def _nonzero(x: Tensor, tiny: float) -> Tensor:
    """Guard a BiCGSTAB denominator against exact zero (breakdown) without changing its sign."""
    return torch.where(x.abs() < tiny, torch.full_like(x, tiny), x)


def _square_matrix(matrix) -> Tensor:
    """``matrix`` as a square dense or CSR tensor (COO converts exactly), or raise."""
    if not isinstance(matrix, Tensor) or matrix.dim() != 2 or matrix.shape[0] != matrix.shape[1]:
        shape = tuple(matrix.shape) if isinstance(matrix, Tensor) else type(matrix).__name__
        raise ArgumentError(f"matrix must be a square 2-D tensor; got {shape}")
    if matrix.layout == torch.sparse_coo:  # the solvers work on CSR
        return matrix.coalesce().to_sparse_csr()
    if matrix.layout not in (torch.strided, torch.sparse_csr):
        raise ArgumentError(f"matrix must be dense, CSR or COO; got layout {matrix.layout}")
    return matrix


def factorize(matrix: Tensor, backend: str = "auto") -> Factorization:
    """Factor a square matrix with the requested backend.

    Args:
        matrix: Square dense, CSR or COO tensor (COO is converted to CSR).
        backend: ``"auto"`` (dense LU for dense matrices; SuperLU for sparse on CPU; dense LU
            up to 8192 rows and BiCGSTAB beyond on other devices), ``"dense"``, ``"sparse_lu"``
            or ``"iterative"``.

    Returns:
        A [`Factorization`][].

    Raises:
        ArgumentError: Unknown backend, or a matrix that is not square or of another layout.
        SolverError: The factorization failed.
    """
    if backend not in BACKENDS:
        raise ArgumentError(f"backend must be one of {BACKENDS}; got {backend!r}")
    matrix = _square_matrix(matrix)
    sparse = matrix.layout == torch.sparse_csr
    if backend == "auto":
        if not sparse:
            backend = "dense"
        elif matrix.device.type == "cpu":
            backend = "sparse_lu"
        else:
            backend = "dense" if matrix.shape[0] <= _DENSE_ON_DEVICE_LIMIT else "iterative"
    if backend == "dense":
        return DenseLU(matrix.to_dense() if sparse else matrix)
    if backend == "sparse_lu":
        if not sparse:
            matrix = csr.csr_from_coo(*_dense_triplets(matrix), tuple(matrix.shape))
        return SparseLU(matrix)
    return IterativeSolver(matrix)


def _dense_triplets(matrix: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    rows, cols = matrix.nonzero(as_tuple=True)
    return rows, cols, matrix[rows, cols]
