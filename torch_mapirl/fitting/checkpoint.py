r"""Checkpoints of :func:`~torch_mapirl.fit_map`: written atomically, read back bit for bit.

A checkpoint is a ``torch.save`` dict in format ``torch_mapirl.fit_map.checkpoint``, version 1:
``step``, ``history``, ``elapsed``, ``status`` (a :class:`~torch_mapirl.MAPStatus` value, or
``None`` for an unfinished fit), and the ``state_dict`` of the reward model and of the
optimizer. It is written to a temporary file and renamed into place, so a reader sees the old
checkpoint or the new one, never half of one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import torch

from torch_mapirl.atomic import atomic_torch_save
from torch_mapirl.errors import ArgumentError
from torch_mapirl.posterior import LogPosterior

__all__ = ["FitState", "save_checkpoint", "load_checkpoint", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION"]

#: The ``format`` entry of every checkpoint.
CHECKPOINT_FORMAT = "torch_mapirl.fit_map.checkpoint"
#: The checkpoint version this module writes and reads.
CHECKPOINT_VERSION = 1


@dataclass
class FitState:
    """Where a fit stands: what a checkpoint holds besides the model and optimizer states.

    Attributes:
        step: Steps taken.
        history: Log posterior after every step, starting with the initial point.
        elapsed: Seconds of fitting (across resumes).
        status: The :class:`~torch_mapirl.MAPStatus` value it stopped with, or ``None``.
    """

    step: int = 0
    history: list[float] = field(default_factory=list)
    elapsed: float = 0.0
    status: str | None = None


def save_checkpoint(
    path: str | os.PathLike, posterior: LogPosterior, optimizer: torch.optim.Optimizer, state: FitState
) -> None:
    """Write a checkpoint atomically.

    Args:
        path: The checkpoint file (its folder is created).
        posterior: The posterior being fitted (its reward model's state is saved).
        optimizer: The optimizer (its state is saved).
        state: Step, history, elapsed time and status.
    """
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "step": state.step,
        "history": list(state.history),
        "elapsed": state.elapsed,
        "status": state.status,
        "reward_model": posterior.reward_model.state_dict(),
        "optimizer": optimizer.state_dict(),
    }
    atomic_torch_save(payload, path)


def load_checkpoint(path: str | os.PathLike, posterior: LogPosterior, optimizer: torch.optim.Optimizer) -> FitState:
    """Load a checkpoint into the reward model and the optimizer.

    Args:
        path: The checkpoint file.
        posterior: The posterior being fitted; its reward model receives the saved state.
        optimizer: The optimizer; it receives the saved state.

    Returns:
        The saved :class:`FitState`.

    Raises:
        ArgumentError: The file is not a ``fit_map`` checkpoint, has another version, or was
            written by a different optimizer.
    """
    payload = torch.load(path, weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ArgumentError(f"{path} is not a fit_map checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ArgumentError(f"{path} has checkpoint version {payload.get('version')}, expected {CHECKPOINT_VERSION}")
    posterior.reward_model.load_state_dict(payload["reward_model"])
    try:
        optimizer.load_state_dict(payload["optimizer"])
    except (ValueError, KeyError) as error:
        raise ArgumentError(f"{path} was written by a different optimizer: {error}") from error
    return FitState(payload["step"], payload["history"], payload["elapsed"], payload["status"])
