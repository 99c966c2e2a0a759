"""Trajectories checked and packed into padded ``(M, H_max)`` tensors: what ``Demonstrations`` holds."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from torch_mapirl.errors import DemonstrationError

__all__ = ["pack"]

_INTEGER_DTYPES = (
    torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8, torch.uint16, torch.uint32, torch.uint64,
)  # fmt: skip


def pack(data, name: str, lengths=None) -> tuple[Tensor, Tensor]:
    """Validate trajectories and pad them into ``(M, H_max)`` int64 plus lengths."""
    rows = _rows(data, name, lengths)
    if not rows:
        raise DemonstrationError(f"{name} must hold at least one trajectory; got none")
    for m, row in enumerate(rows):
        _check_row(row, m, name)
    sizes = torch.tensor([row.numel() for row in rows], dtype=torch.int64)
    padded = torch.zeros(len(rows), int(sizes.max()), dtype=torch.int64, device=rows[0].device)
    for m, row in enumerate(rows):
        padded[m, : row.numel()] = row.to(torch.int64)
    return padded, sizes.to(padded.device)


def _rows(data, name: str, lengths) -> list[Tensor]:
    """Split ``data`` into one tensor per trajectory (rows of a tensor, cut to ``lengths``)."""
    if isinstance(data, np.ndarray):
        data = torch.from_numpy(np.ascontiguousarray(data))  # a NumPy (M, H) array is a tensor of trajectories
    if isinstance(data, Tensor):
        if data.dim() != 2:
            raise DemonstrationError(
                f"{name} must be a 2-D (M, H) tensor or a list of 1-D trajectories; got shape {tuple(data.shape)}"
            )
        return list(data) if lengths is None else _cut(data, name, lengths)
    if lengths is not None:
        raise DemonstrationError(f"lengths needs {name} as a padded 2-D tensor; got {type(data).__name__}")
    if isinstance(data, Sequence) and not isinstance(data, (str, bytes)):
        return [torch.as_tensor(row) for row in data]
    raise DemonstrationError(f"{name} must be a tensor or a sequence of trajectories; got {type(data).__name__}")


def _cut(data: Tensor, name: str, lengths) -> list[Tensor]:
    """Rows of a padded ``(M, H)`` tensor, row ``m`` cut to its first ``lengths[m]`` entries."""
    lengths = torch.as_tensor(lengths)
    num, width = data.shape
    if lengths.shape != (num,) or lengths.dtype not in _INTEGER_DTYPES:
        raise DemonstrationError(
            f"lengths must be {num} integers, one per {name} trajectory; "
            f"got shape {tuple(lengths.shape)} and dtype {lengths.dtype}"
        )
    sizes = lengths.tolist()
    for m, size in enumerate(sizes):
        if not 1 <= size <= width:
            raise DemonstrationError(f"lengths[{m}] = {size} is outside [1, {width}], the width of {name}")
    return [data[m, :size] for m, size in enumerate(sizes)]


def _check_row(row: Tensor, m: int, name: str) -> None:
    """Raise unless trajectory ``m`` is a non-empty 1-D tensor of non-negative integers."""
    if row.dim() != 1:
        raise DemonstrationError(f"{name} trajectory {m} must be 1-D; got shape {tuple(row.shape)}")
    if row.numel() == 0:
        raise DemonstrationError(f"{name} trajectory {m} is empty; every trajectory needs >= 1 step")
    if row.dtype not in _INTEGER_DTYPES:
        raise DemonstrationError(f"{name} must hold integer indices; trajectory {m} has dtype {row.dtype}")
    if row.dtype in (torch.uint16, torch.uint32):
        return  # non-negative by type, and within int64
    if row.dtype == torch.uint64:  # past 2**63 - 1 it would wrap to a negative int64
        large = (row.view(torch.int64) < 0).nonzero()
        if large.shape[0]:
            h = int(large[0, 0])
            raise DemonstrationError(f"{name}[{m}, {h}] is too large for an index (past 2**63 - 1)")
        return
    negative = (row < 0).nonzero()
    if negative.shape[0]:
        h = int(negative[0, 0])
        raise DemonstrationError(f"{name}[{m}, {h}] = {int(row[h])} is negative")
