"""Validation of MDP components, with messages that name argument, rule and first offender.

Kept apart from [`torch_mapirl.mdp.tabular`][] so that the class stays readable; every
function here either returns a cleaned tensor or raises an error from [`torch_mapirl.errors`][].
"""

from __future__ import annotations

import numbers

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.errors import MDPTypeError, MDPValidationError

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
