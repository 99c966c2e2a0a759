"""SuperLU (scipy) of sparse CPU systems, and solves through a shared fill-reducing order.

The one module of ``mdp`` that calls scipy. [`SparseLU`][] factors ``I − γT^π`` without pivoting
in symmetric mode (the matrix is row diagonally dominant); [`PermutedFactorization`][] solves
through the factorization of a symmetrically permuted copy, so that policies whose systems share
a pattern share one ordering, computed once per MDP: the [`SharedOrdering`][], which also factors
a policy's rows on NumPy arrays.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError, SolverError
from torch_mapirl.mdp._factorization import Factorization, _finite

__all__ = ["SparseLU", "PermutedFactorization", "SharedOrdering"]

_TORCH_DTYPES = {np.dtype(np.float64): torch.float64, np.dtype(np.float32): torch.float32}
# What splu passes SuperLU for `_factor`'s no-pivoting, natural-order case.
_NATURAL_OPTIONS = {
    "SymmetricMode": True,
    "Equil": False,
    "DiagPivotThresh": 0.0,
    "ColPerm": "NATURAL",
    "PanelSize": 1,
    "Relax": 1,
}

_SUPERLU: list = []  # SuperLU's entry point in scipy (under splu), imported on the first factorization


def _gstrf():
    """The ``gstrf`` of scipy, or ``None`` in a scipy that moved it (then ``splu``, same factors, is used).

    Imported on first use, as the rest of scipy in this module.
    """
    if not _SUPERLU:
        try:
            from scipy.sparse.linalg._dsolve import _superlu
        except ImportError:  # pragma: no cover
            _SUPERLU.append(None)
        else:
            _SUPERLU.append(_superlu)
    module = _SUPERLU[0]
    return None if module is None else module.gstrf


def _csc(*args):
    """How SuperLU builds its ``L`` and ``U`` when they are asked for."""
    import scipy.sparse as sp

    return sp.csc_array(*args)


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

    @classmethod
    def from_canonical(cls, crow: np.ndarray, col: np.ndarray, values: np.ndarray) -> SparseLU:
        """Factor, in natural order, a CSR matrix whose rows hold sorted, distinct columns.

        SuperLU's own entry point is called, as ``splu`` calls it with `_factor`'s options; only
        ``splu``'s checks of canonical form and index dtype are skipped (10–40 µs per
        factorization on the paper's grids, where one takes 80–300 µs).

        Args:
            crow: ``(n + 1,)`` row pointers, C int.
            col: Column indices, C int, sorted and distinct within each row.
            values: The entries.
        """
        gstrf = _gstrf()
        if gstrf is None:  # pragma: no cover - a scipy that moved it: splu gives the same factors
            return cls.from_arrays(crow, col, values, ordering="natural")
        self = cls.__new__(cls)
        self.size = int(crow.shape[0]) - 1
        self.dtype, self.device = _TORCH_DTYPES[values.dtype], torch.device("cpu")
        try:
            self._lu = gstrf(
                self.size, len(values), values, col, crow, csc_construct_func=_csc, ilu=False, options=_NATURAL_OPTIONS
            )
        except RuntimeError as error:
            raise SolverError(f"sparse LU failed: {error}") from error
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
        ordering: The [`SharedOrdering`][] that made it, if one did (the NumPy loop's fast paths
            take only the factorizations of their own ordering).
    """

    def __init__(
        self, inner: Factorization, order: Tensor, position: Tensor, *, ordering: SharedOrdering | None = None
    ) -> None:
        self.inner, self.order, self.position, self.ordering = inner, order, position, ordering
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


class SharedOrdering:
    r"""One fill-reducing order for every deterministic policy's ``I − γT^π`` of a sparse MDP.

    Made once per MDP by ``shared_ordering`` (in ``_policies``) and kept on the MDP. Its
    [`factorize`][] gathers a policy's rows of the pre-permuted system on NumPy arrays and hands
    them to SuperLU directly (they are canonical already, which ``splu`` would check again).

    Args:
        permuted: ``(A·S, S)`` CSR system rows in the order's labels: row ``a·S + i`` is system
            row ``a·S + order[i]`` with its columns relabelled by ``position``.
        order: ``(S,)`` int64, the original index of each row of the permuted system.
        position: ``(S,)`` int64 inverse of ``order``.
    """

    def __init__(self, permuted: Tensor, order: Tensor, position: Tensor) -> None:
        self.permuted, self.order, self.position = permuted, order, position
        self.num_states = int(order.numel())
        self.crow = permuted.crow_indices().numpy().astype(np.int64)
        self.col = permuted.col_indices().numpy().astype(np.intc)
        self.values = permuted.values().numpy()
        self.order_np, self.position_np = order.numpy(), position.numpy()
        self.states = np.arange(self.num_states)

    def factorize(self, policy: np.ndarray) -> PermutedFactorization:
        """SuperLU of ``I − γT^π`` in this order; row ``i`` is row ``π(order[i])·S + i``."""
        S, crow = self.num_states, self.crow
        rows = policy[self.order_np] * S + self.states
        starts = crow[rows]
        counts = crow[rows + 1] - starts
        out_crow = np.zeros(S + 1, dtype=np.intc)
        np.cumsum(counts, out=out_crow[1:])
        position = np.arange(int(out_crow[-1])) + np.repeat(starts - out_crow[:-1], counts)
        inner = SparseLU.from_canonical(out_crow, self.col[position], self.values[position])
        return PermutedFactorization(inner, self.order, self.position, ordering=self)
