"""Small, device-agnostic helpers for torch CSR matrices.

torch's CSR support is marked beta and warns on construction; the library validates its
own inputs, so it builds CSR tensors with ``check_invariants=False`` and silences only that
beta notice. Indices are int32 whenever the sizes allow, which halves index traffic in the
sparse matrix-vector products that dominate value iteration.
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor

_INT32_LIMIT = 2**31 - 1


def index_dtype(nrows: int, ncols: int, nnz: int) -> torch.dtype:
    """Return int32 when every index and offset fits, else int64."""
    return torch.int32 if max(nrows, ncols, nnz) < _INT32_LIMIT else torch.int64


def csr(crow: Tensor, col: Tensor, values: Tensor, shape: tuple[int, int]) -> Tensor:
    """Build a CSR tensor from already-valid components without torch's beta warning."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        return torch.sparse_csr_tensor(crow, col, values, size=shape, check_invariants=False)


def csr_from_coo(rows: Tensor, cols: Tensor, values: Tensor, shape: tuple[int, int]) -> Tensor:
    """Build a CSR matrix from coordinate triplets, summing duplicate entries.

    Args:
        rows: Row index of each entry, any integer dtype, shape (nnz,).
        cols: Column index of each entry, shape (nnz,).
        values: Value of each entry, shape (nnz,).
        shape: (nrows, ncols).

    Returns:
        A CSR tensor with sorted column indices within each row and int32 indices when they fit.
    """
    nrows, ncols = shape
    key = rows.to(torch.int64) * ncols + cols.to(torch.int64)
    key, order = torch.sort(key, stable=True)
    unique_key, inverse = torch.unique_consecutive(key, return_inverse=True)
    summed = torch.zeros(unique_key.numel(), dtype=values.dtype, device=values.device)
    summed.index_add_(0, inverse, values[order])
    dtype = index_dtype(nrows, ncols, unique_key.numel())
    counts = torch.bincount(unique_key // ncols, minlength=nrows)
    crow = torch.zeros(nrows + 1, dtype=torch.int64, device=values.device)
    crow[1:] = torch.cumsum(counts, 0)
    return csr(crow.to(dtype), (unique_key % ncols).to(dtype), summed, (nrows, ncols))


def row_indices(matrix: Tensor) -> Tensor:
    """The row index (int64) of every stored entry of a CSR matrix."""
    crow = matrix.crow_indices().to(torch.int64)
    counts = crow[1:] - crow[:-1]
    return torch.repeat_interleave(torch.arange(counts.numel(), device=crow.device), counts)


def transpose(matrix: Tensor) -> Tensor:
    """The transpose of a CSR matrix, as a CSR matrix."""
    nrows, ncols = matrix.shape
    return csr_from_coo(matrix.col_indices(), row_indices(matrix), matrix.values(), (ncols, nrows))


def gather_rows(matrix: Tensor, rows: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Select rows of a CSR matrix, returning the COO triplets of the selection.

    Args:
        matrix: CSR matrix (n, m).
        rows: int64 indices (k,) of the rows to take, in output order.

    Returns:
        (out_rows, cols, values): output row index in [0, k), int64 column index and value of
        every stored entry of the selected rows.
    """
    out_crow, position = _gathered_positions(matrix, rows)
    counts = out_crow[1:] - out_crow[:-1]
    out_rows = torch.repeat_interleave(torch.arange(rows.numel(), device=rows.device), counts)
    return out_rows, matrix.col_indices()[position].to(torch.int64), matrix.values()[position]


def gather_rows_csr(matrix: Tensor, rows: Tensor) -> Tensor:
    """Select rows of a CSR matrix as a new CSR matrix (k, m), without any sort."""
    out_crow, position = _gathered_positions(matrix, rows)
    dtype = matrix.crow_indices().dtype
    return csr(
        out_crow.to(dtype),
        matrix.col_indices()[position],
        matrix.values()[position],
        (rows.numel(), matrix.shape[1]),
    )


def _gathered_positions(matrix: Tensor, rows: Tensor) -> tuple[Tensor, Tensor]:
    """Row pointers of the selection and the storage position of each of its entries."""
    crow = matrix.crow_indices().to(torch.int64)
    starts = crow[rows]
    counts = crow[rows + 1] - starts
    out_crow = torch.zeros(rows.numel() + 1, dtype=torch.int64, device=rows.device)
    torch.cumsum(counts, 0, out=out_crow[1:])
    # Entry j of the selection sits at starts[row(j)] + (j − out_crow[row(j)]).
    shift = torch.repeat_interleave(starts - out_crow[:-1], counts, output_size=int(out_crow[-1]))
    return out_crow, torch.arange(shift.numel(), device=rows.device) + shift


def to_device(matrix: Tensor, device: torch.device | str | None, dtype: torch.dtype | None) -> Tensor:
    """Move a CSR matrix, keeping its index dtype (``Tensor.to`` may widen it)."""
    return csr(
        matrix.crow_indices().to(device),
        matrix.col_indices().to(device),
        matrix.values().to(device=device, dtype=dtype),
        tuple(matrix.shape),
    )


def product(matrix: Tensor, dense: Tensor, matrix_t: Tensor | None = None) -> Tensor:
    """``matrix @ dense`` for a CSR ``matrix`` and a ``(K,)`` or ``(K, b)`` ``dense``, differentiable in ``dense``.

    torch's own CSR product has no rule for ``torch.func`` transforms (``grad``, ``vmap``,
    ``jacrev`` fail with "Sparse CSR tensors do not have strides") and re-transposes the matrix
    (a sort) in every backward pass. Here the backward is the product with ``matrix_t`` — pass
    it when the same matrix is used often, so it is transposed once — and both directions have
    a ``vmap`` rule, so gradients, Jacobians and Hessians through CSR features work.

    Args:
        matrix: ``(S, K)`` CSR.
        dense: ``(K,)`` or ``(K, b)``.
        matrix_t: ``matrix``'s transpose as CSR (computed in the backward when omitted).

    Returns:
        ``(S,)`` or ``(S, b)``.
    """
    return _Product.apply(dense, _Pair(matrix, matrix_t))


class _Pair:
    """A CSR matrix and its transpose, handed to the Function as one non-tensor argument.

    torch.func lifts every tensor argument of an autograd Function into its own wrapper, which a
    CSR tensor does not support; held here, the matrices pass through untouched.
    """

    __slots__ = ("matrix", "matrix_t")

    def __init__(self, matrix: Tensor, matrix_t: Tensor | None) -> None:
        self.matrix, self.matrix_t = matrix, matrix_t

    def transposed(self) -> _Pair:
        """The pair for ``Mᵀ`` (transposing ``M`` now if its transpose was not given)."""
        return _Pair(transpose(self.matrix) if self.matrix_t is None else self.matrix_t, self.matrix)


def multiply(matrix: Tensor, dense: Tensor) -> Tensor:
    """``matrix @ dense`` for a CSR ``matrix``, without autograd (the kernel of [`product`][])."""
    if dense.dim() == 1:
        return (matrix @ dense[:, None])[:, 0]
    columns = dense.reshape(dense.shape[0], -1)
    return (matrix @ columns).reshape(matrix.shape[0], *dense.shape[1:])


class _Product(torch.autograd.Function):
    """``x ↦ M x`` with backward ``Mᵀ g`` (itself a ``_Product``), forward derivative and vmap rule."""

    @staticmethod
    def forward(dense: Tensor, pair: _Pair) -> Tensor:
        """The product."""
        return multiply(pair.matrix, dense)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        """Keep the matrices (constants: no gradient flows into them)."""
        ctx.pair = inputs[1]

    @staticmethod
    def backward(ctx, grad: Tensor):
        """``Mᵀ grad``, differentiable again (a ``_Product`` with the roles swapped)."""
        return _Product.apply(grad, ctx.pair.transposed()), None

    @staticmethod
    def jvp(ctx, dense_tangent: Tensor, _):
        """The product is linear: its forward derivative is the product of the tangent."""
        return _Product.apply(dense_tangent, ctx.pair)

    @staticmethod
    def vmap(info, in_dims, dense: Tensor, pair: _Pair):
        """A batch of vectors is a matrix of columns: one product for the whole batch."""
        if in_dims[0] is None:
            return _Product.apply(dense, pair), None
        moved = dense.movedim(in_dims[0], -1)  # (K, ..., batch)
        return _Product.apply(moved, pair), moved.dim() - 1
