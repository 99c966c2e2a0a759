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

import abc
import math
import warnings

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError, ConvergenceWarning, SolverError
from torch_mapirl.mdp import _csr as csr

__all__ = [
    "Factorization",
    "DenseLU",
    "SparseLU",
    "IterativeSolver",
    "PermutedFactorization",
    "factorize",
    "BACKENDS",
]

BACKENDS = ("auto", "dense", "sparse_lu", "iterative")

# Largest system that ``auto`` densifies on an accelerator rather than iterate.
_DENSE_ON_DEVICE_LIMIT = 8192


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


_TORCH_DTYPES = {np.dtype(np.float64): torch.float64, np.dtype(np.float32): torch.float32}


class SparseLU(Factorization):
    """SuperLU factorization (scipy) of a sparse CPU matrix.

    Args:
        matrix: Square CSR tensor on the CPU.
        pivot: Use threshold partial pivoting. ``False`` (no pivoting, symmetric mode) is safe
            and fastest for diagonally dominant matrices such as ``I − γT^π``.
        ordering: ``"mmd"`` (minimum degree on ``Aᵀ + A``, computed by SuperLU) or
            ``"natural"`` (the matrix is already in a fill-reducing order, see
            `PermutedFactorization`).
    """

    def __init__(self, matrix: Tensor, *, pivot: bool = False, ordering: str = "mmd") -> None:
        if matrix.device.type != "cpu":
            raise ArgumentError("SparseLU runs on the CPU only; use backend='iterative' on other devices")
        self.size = int(matrix.shape[0])
        self.dtype, self.device = matrix.dtype, matrix.device
        arrays = (matrix.crow_indices().numpy(), matrix.col_indices().numpy(), matrix.values().numpy())
        self._factor(*arrays, pivot=pivot, ordering=ordering)

    @classmethod
    def from_arrays(cls, crow: np.ndarray, col: np.ndarray, values: np.ndarray, *, ordering: str = "mmd") -> SparseLU:
        """Factor the CSR matrix ``(crow, col, values)`` given as NumPy arrays (no torch round trip).

        The seam of [`factorize_policy`][torch_mapirl.mdp.factorize_policy], which gathers a
        policy's rows in NumPy: on small systems torch's per-op dispatch cost more than the gather.
        """
        self = cls.__new__(cls)
        self.size = int(crow.shape[0]) - 1
        self.dtype, self.device = _TORCH_DTYPES[values.dtype], torch.device("cpu")
        self._factor(crow, col, values, pivot=False, ordering=ordering)
        return self

    def _factor(self, crow: np.ndarray, col: np.ndarray, values: np.ndarray, *, pivot: bool, ordering: str) -> None:
        import scipy.sparse as sp
        import scipy.sparse.linalg as sla

        # A CSR matrix read as CSC is its transpose: factor Aᵀ without a format conversion and
        # swap the meaning of `transpose` in solve().
        a_t = sp.csc_matrix((values, col, crow), shape=(self.size, self.size))
        # Equilibration is pointless for these well-scaled systems, and single-column panels
        # without supernode relaxation measured 25-35% faster on gridworld systems (10² to 10⁵
        # states): their factors are too thin for BLAS-3 panels to pay off.
        options = {"Equil": False} if pivot else {"SymmetricMode": True, "Equil": False}
        try:
            self._lu = sla.splu(
                a_t,
                permc_spec="COLAMD" if pivot else ("NATURAL" if ordering == "natural" else "MMD_AT_PLUS_A"),
                diag_pivot_thresh=1.0 if pivot else 0.0,
                relax=1,
                panel_size=1,
                options=options,
            )
        except RuntimeError as error:
            raise SolverError(f"sparse LU failed: {error}") from error

    @property
    def nbytes(self) -> int:
        """``L`` and ``U`` (values and row indices) and the two permutations."""
        return int(self._lu.nnz) * (self.dtype.itemsize + 4) + 2 * 4 * self.size

    def solve(self, rhs: Tensor, *, transpose: bool = False) -> Tensor:
        """Solve as [`Factorization.solve`][], with SuperLU on the CPU (the result keeps ``rhs``'s dtype)."""
        self._check_rhs(rhs)
        return self.solve_reordered(rhs, None, None, transpose=transpose)

    def solve_reordered(self, rhs: Tensor, order, position, *, transpose: bool = False) -> Tensor:
        """``x[position]`` for ``B x = rhs[order]``, the reordering done in NumPy around SuperLU.

        `PermutedFactorization`'s solve: two NumPy
        gathers on the arrays SuperLU reads and writes cost less than two torch gathers beside them.

        Args:
            rhs: ``(n,)`` or ``(n, k)`` on the CPU.
            order (np.ndarray | None): Rows of ``rhs`` in ``B``'s order, or ``None``.
            position (np.ndarray | None): Rows of the solution in the original order, or ``None``.
            transpose: Solve with ``Bᵀ``.
        """
        b = rhs.detach().cpu().numpy()
        b = np.ascontiguousarray(b) if order is None else b[order]
        x = self._lu.solve(b, trans="N" if transpose else "T")
        x = torch.from_numpy(x if position is None else x[position])
        return _finite(x if x.dtype == rhs.dtype else x.to(rhs.dtype), "sparse LU")

    @property
    def column_permutation(self) -> np.ndarray:
        """SuperLU's column permutation ``perm_c`` of the factored matrix."""
        return self._lu.perm_c


class PermutedFactorization(Factorization):
    r"""Solve ``A x = b`` through a factorization of ``B = P A Pᵀ`` (``(P v)[i] = v[order[i]]``).

    Policy-evaluation systems of one MDP often share a sparsity pattern, so a fill-reducing
    order computed once can be reused by every policy; SuperLU then skips its own ordering.

    Args:
        inner: Factorization of ``B``.
        order: ``(n,)`` int64, the original index of each row of ``B``.
        position: ``(n,)`` int64 inverse of ``order``.
    """

    def __init__(self, inner: Factorization, order: Tensor, position: Tensor) -> None:
        self.inner, self.order, self.position = inner, order, position
        self.size, self.dtype, self.device = inner.size, inner.dtype, inner.device
        on_numpy = isinstance(inner, SparseLU) and order.device.type == "cpu"
        self._numpy = (order.numpy(), position.numpy()) if on_numpy else None

    @property
    def nbytes(self) -> int:
        """The inner factors and the two index vectors."""
        return self.inner.nbytes + 2 * 8 * self.size

    def solve(self, rhs: Tensor, *, transpose: bool = False) -> Tensor:
        """Solve as [`Factorization.solve`][], permuting ``rhs`` into ``B``'s order and back."""
        self._check_rhs(rhs)
        if self._numpy is not None and rhs.device.type == "cpu":
            return self.inner.solve_reordered(rhs, *self._numpy, transpose=transpose)
        return self.inner.solve(rhs[self.order], transpose=transpose)[self.position]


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
