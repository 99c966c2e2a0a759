r"""Validation of an MDP's arrays: shapes, stochasticity, absorbing states, feature layouts.

Validation of MDP components, with messages that name argument, rule and first offender.

Kept apart from `_tabular` so that the class stays readable; every
function here either returns a cleaned tensor or raises an error from [`torch_mapirl.errors`][].

Parsing of the MDP's components into their stored layouts, with messages naming the offender.

[`TabularMDP`][torch_mapirl.TabularMDP] stores transitions once, as the action-major
matrix ``T[a·S + s, s'] = P(s' | s, a)`` of shape ``(S·A, S)``, dense or CSR, and features
dense or CSR. These functions turn what a user passes into those layouts, or raise.
"""

from __future__ import annotations

import numbers

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.errors import MDPTypeError, MDPValidationError
from torch_mapirl.mdp import _csr as csr

__all__ = ["validated_transition_matrix", "validated_features", "move_tensor"]


SUPPORTED_DTYPES = (torch.float32, torch.float64)

# How far a probability vector may sum from 1 and still be accepted. Looser for float32, whose
# rounding of a 0.775/0.075 row alone is ~1e-7; nothing is renormalized either way.
_SUM_TOLERANCE = {torch.float64: 1e-10, torch.float32: 1e-5}


def sum_tolerance(dtype: torch.dtype) -> float:
    """The accepted |sum - 1| of a probability vector stored in ``dtype``."""
    return _SUM_TOLERANCE[dtype]


def as_tensor(value, name: str) -> Tensor:
    """Convert array-likes to tensors; plain Python float lists become float64."""
    if isinstance(value, Tensor):
        return value
    try:
        return torch.as_tensor(np.asarray(value))
    except (TypeError, ValueError) as error:
        raise MDPTypeError(f"{name} must be a tensor or array-like; got {type(value).__name__}") from error


def check_float_dtype(tensor: Tensor, name: str) -> None:
    """Raise unless ``tensor`` is float32 or float64."""
    if tensor.dtype not in SUPPORTED_DTYPES:
        raise MDPTypeError(f"{name} must be a floating tensor (float32 or float64); got {tensor.dtype}")


def format_index(index) -> str:
    """Render an index tuple the way a user would type it: ``[3, 1, 0]``."""
    return "[" + ", ".join(str(int(i)) for i in index) + "]"


def first_true(mask: Tensor) -> tuple[int, ...] | None:
    """The first (row-major) index where ``mask`` is true, or None."""
    hits = mask.nonzero()
    return None if hits.shape[0] == 0 else tuple(int(i) for i in hits[0])


def check_finite_nonnegative(values: Tensor, name: str, index_of) -> None:
    """Raise at the first non-finite or negative entry of ``values``.

    Args:
        values: Tensor to check.
        name: Argument name for the message.
        index_of: Maps the flat-or-tuple index found in ``values`` to the user-facing index tuple.
    """
    bad = first_true(~torch.isfinite(values))
    if bad is not None:
        raise MDPValidationError(f"{name}{format_index(index_of(bad))} = {values[bad].item()} is not finite")
    bad = first_true(values < 0)
    if bad is not None:
        raise MDPValidationError(
            f"{name}{format_index(index_of(bad))} = {values[bad].item():.6g} is negative; probabilities must be >= 0"
        )


def check_row_sums(sums: Tensor, name: str, suffix: str) -> None:
    """Raise at the first entry of ``sums`` (shape (S, A) or (S,)) that is not 1."""
    tolerance = sum_tolerance(sums.dtype)
    bad = first_true((sums - 1).abs() > tolerance)
    if bad is not None:
        hint = ""
        if abs(sums[bad].item() - 1) <= 1e-5:  # float32 rounding (or a float32 source cast up)
            hint = (
                "; this looks like float32 rounding: nothing is renormalized silently, so renormalize "
                f"explicitly in float64 first, e.g. {name} = {name}.double(); {name} /= {name}.sum(-1, keepdim=True)"
            )
        raise MDPValidationError(
            f"{name}{format_index(bad)[:-1]}{suffix}] sums to {sums[bad].item():.12g}, "
            f"expected 1 (tolerance {tolerance:g}){hint}"
        )


def check_discount(discount) -> float:
    """Return the discount as a float in [0, 1] or raise (γ = 1 serves finite horizons only)."""
    if isinstance(discount, Tensor):
        if discount.numel() != 1:
            raise MDPValidationError(f"discount must be a scalar; got a tensor of shape {tuple(discount.shape)}")
        discount = discount.item()
    if isinstance(discount, bool) or not isinstance(discount, numbers.Real):
        raise MDPTypeError(f"discount must be a real number; got {type(discount).__name__}")
    discount = float(discount)
    if not (0.0 <= discount <= 1.0):
        raise MDPValidationError(f"discount must lie in [0, 1] (1 for finite-horizon use only); got {discount}")
    return discount


def check_initial(initial, num_states: int, dtype: torch.dtype, device) -> Tensor:
    """Validate the initial distribution (None means uniform) and return it as ``dtype``."""
    if initial is None:
        return torch.full((num_states,), 1.0 / num_states, dtype=dtype, device=device)
    initial = as_tensor(initial, "initial")
    if initial.is_sparse or initial.layout != torch.strided:
        initial = initial.to_dense()
    if not (initial.is_floating_point() or initial.dtype in (torch.int32, torch.int64)):
        raise MDPTypeError(f"initial must be a real tensor; got {initial.dtype}")
    if tuple(initial.shape) != (num_states,):
        raise MDPValidationError(
            f"initial must have shape ({num_states},) to match transitions; got {tuple(initial.shape)}"
        )
    initial = initial.to(device=device, dtype=dtype)
    check_finite_nonnegative(initial, "initial", lambda index: index)
    total = initial.sum().item()
    tolerance = sum_tolerance(dtype)
    if abs(total - 1.0) > tolerance:
        raise MDPValidationError(
            f"initial sums to {total:.12g}, expected 1 (tolerance {tolerance:g}); "
            "it must be a probability distribution over states"
        )
    return initial


def move_tensor(tensor: Tensor, device, dtype) -> Tensor:
    """``tensor.to(device, dtype)`` that keeps a CSR matrix's compact int32 indices."""
    if tensor.layout == torch.sparse_csr:
        return csr.to_device(tensor, device, dtype)
    return tensor.to(device=device, dtype=dtype)


def validated_transition_matrix(transitions) -> tuple[Tensor, int, int]:
    """Check the transitions and return the action-major ``(S·A, S)`` matrix, S and A.

    Args:
        transitions (Tensor): ``(S, A, S)`` dense or COO, or an action-major ``(S·A, S)`` CSR matrix.

    Returns:
        The ``(S·A, S)`` matrix (dense, or CSR with int32 indices where they fit), S and A.

    Raises:
        MDPTypeError: Not a floating tensor or array-like.
        MDPValidationError: Wrong shape, negative or non-finite entries, or rows that do not
            sum to 1 (the first offender is named).
    """
    transitions = as_tensor(transitions, "transitions")
    check_float_dtype(transitions, "transitions")
    if transitions.layout == torch.sparse_csr:
        return _validated_csr(transitions)
    if transitions.dim() != 3:
        raise MDPValidationError(
            f"transitions must be 3-D (S, A, S), or a CSR matrix (S*A, S); got shape {tuple(transitions.shape)}"
        )
    S, A, S2 = transitions.shape
    if S == 0 or A == 0 or S2 == 0:
        raise MDPValidationError(f"transitions must be non-empty; got shape {tuple(transitions.shape)}")
    if S != S2:
        raise MDPValidationError(
            f"transitions must have shape (S, A, S) with equal first and last dims; got {tuple(transitions.shape)}"
        )
    if transitions.layout == torch.sparse_coo:
        coo = transitions.coalesce()
        s, a, s_next = coo.indices()
        values = coo.values()
        check_finite_nonnegative(values, "transitions", lambda i: (s[i[0]], a[i[0]], s_next[i[0]]))
        matrix = csr.csr_from_coo(a * S + s, s_next, values, (A * S, S))
        _check_sparse_row_sums(matrix, S, A)
        return matrix, S, A
    check_finite_nonnegative(transitions, "transitions", lambda index: index)
    check_row_sums(transitions.sum(-1), "transitions", ", :")
    return transitions.transpose(0, 1).reshape(A * S, S).contiguous(), S, A


def _validated_csr(matrix: Tensor) -> tuple[Tensor, int, int]:
    rows, S = matrix.shape
    if rows == 0 or S == 0 or rows % S != 0:
        raise MDPValidationError(
            "a CSR transitions matrix must have shape (S*A, S) with S*A a positive multiple of S; "
            f"got {tuple(matrix.shape)}"
        )
    A = rows // S
    crow = matrix.crow_indices().to(torch.int64)
    col = matrix.col_indices().to(torch.int64)
    if crow.numel() != rows + 1 or int(crow[0]) != 0 or int(crow[-1]) != col.numel():
        raise MDPValidationError("transitions CSR crow_indices are malformed")
    bad = first_true(crow[1:] < crow[:-1])
    if bad is not None:
        raise MDPValidationError(f"transitions CSR crow_indices decrease at row {bad[0]}")
    bad = first_true((col < 0) | (col >= S))
    row_of = csr.row_indices(matrix)
    if bad is not None:
        r = int(row_of[bad[0]])
        raise MDPValidationError(
            f"transitions[{r % S}, {r // S}, :] has next-state index {int(col[bad[0]])} outside [0, {S})"
        )
    check_finite_nonnegative(
        matrix.values(),
        "transitions",
        lambda i: (int(row_of[i[0]]) % S, int(row_of[i[0]]) // S, int(col[i[0]])),
    )
    dtype = csr.index_dtype(rows, S, col.numel())
    clean = csr.csr(crow.to(dtype), col.to(dtype), matrix.values(), (rows, S))
    _check_sparse_row_sums(clean, S, A)
    return clean, S, A


def _check_sparse_row_sums(matrix: Tensor, S: int, A: int) -> None:
    sums = torch.zeros(A * S, dtype=matrix.dtype, device=matrix.device)
    sums.index_add_(0, csr.row_indices(matrix), matrix.values())
    check_row_sums(sums.view(A, S).t(), "transitions", ", :")


def validated_features(features, S: int, A: int, dtype, device) -> tuple[Tensor | None, str | None]:
    """Check reward features and return them in the stored layout with their kind.

    Args:
        features (Tensor | None): ``None``, ``(S, K)`` or ``(S, A, K)``; dense, COO or (2-D) CSR.
        S: Number of states.
        A: Number of actions.
        dtype (torch.dtype): The MDP's floating dtype.
        device (torch.device): The MDP's device.

    Returns:
        ``(features, kind)``: dense features or a CSR matrix (``(S, K)``, or action-major
        ``(S·A, K)`` for state-action features), and ``"state"`` or ``"state_action"``;
        ``(None, None)`` without features.

    Raises:
        MDPTypeError: Not real-valued, or an unsupported layout.
        MDPValidationError: Wrong shape, no columns, or a non-finite entry (named).
    """
    if features is None:
        return None, None
    features = as_tensor(features, "features").to(device=device)
    kind = _feature_kind(features, S, A)
    if features.layout == torch.strided:
        features = features.to(dtype)
        bad = first_true(~torch.isfinite(features))
        if bad is not None:
            raise MDPValidationError(f"features{format_index(bad)} = {features[bad].item()} is not finite")
        return features, kind
    return _sparse_features(features, kind, S, A, dtype), kind


_FEATURE_INTEGER_DTYPES = (torch.bool, torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64)


def _feature_kind(features: Tensor, S: int, A: int) -> str:
    """``"state"`` or ``"state_action"`` after checking the features' dtype and shape."""
    if features.is_complex() or not (features.is_floating_point() or features.dtype in _FEATURE_INTEGER_DTYPES):
        raise MDPTypeError(f"features must be a real tensor; got {features.dtype}")
    shape = tuple(features.shape)
    expected = f"(S, K) = ({S}, K) or (S, A, K) = ({S}, {A}, K)"
    if len(shape) not in (2, 3) or shape[0] != S or (len(shape) == 3 and shape[1] != A):
        raise MDPValidationError(f"features must have shape {expected}; got {shape}")
    if shape[-1] == 0:
        raise MDPValidationError(f"features must have at least one column (K >= 1); got {shape}")
    return "state" if len(shape) == 2 else "state_action"


def _sparse_features(features: Tensor, kind: str, S: int, A: int, dtype) -> Tensor:
    """COO or CSR features as a checked CSR matrix (action-major rows for state-action features)."""
    shape = tuple(features.shape)
    if features.layout == torch.sparse_csr:
        if kind != "state":
            raise MDPValidationError("CSR features must be 2-D (S, K); use COO for (S, A, K)")
        features = features.to_sparse_coo()
    if features.layout != torch.sparse_coo:
        raise MDPTypeError(f"features layout {features.layout} is not supported; use dense, COO or CSR")
    coo = features.coalesce()
    values, index = coo.values().to(dtype), coo.indices()
    bad = first_true(~torch.isfinite(values))
    if bad is not None:
        raise MDPValidationError(f"features{format_index(index[:, bad[0]])} = {values[bad].item()} is not finite")
    if kind == "state":
        return csr.csr_from_coo(index[0], index[1], values, (S, shape[1]))
    rows = index[1] * S + index[0]
    return csr.csr_from_coo(rows, index[2], values, (A * S, shape[2]))
