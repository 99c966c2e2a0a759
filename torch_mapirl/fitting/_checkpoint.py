r"""Checkpoints of [`fit_map`][torch_mapirl.fit_map]: written atomically, read back bit for bit.

A checkpoint is a ``torch.save`` dict in format ``torch_mapirl.fit_map.checkpoint``, version 3:
``step``, ``history``, ``elapsed``, ``status`` (a [`MAPStatus`][torch_mapirl.MAPStatus] value, or
``None`` for an unfinished fit), optionally ``kink_steps`` and ``last_step``, the
``state_dict`` of the reward model and of the optimizer, and the ``fingerprint`` of the fit
(`_fingerprint`): a checkpoint is resumed only by the fit that wrote
it — same MDP, data, prior, likelihood and hyperparameters, reward-model structure, optimizer
and settings — and any other is refused naming what differs.
Version 3 adds a ``checksum`` of the content: a file with one altered value is refused. Its
fields are checked too (a finite weight, a history of finite floats, finite elapsed seconds).
Version 2 files (no checksum) still resume; version 1 files (no fingerprint) with a warning that
they cannot be checked.
It is written to a temporary file and renamed into place, so a reader sees the old checkpoint
or the new one, never half of one.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import torch

from torch_mapirl._atomic import atomic_torch_save
from torch_mapirl._caller import warn_at_caller
from torch_mapirl._posterior import LogPosterior
from torch_mapirl._reading import read_torch_file, require_entries, with_checksum
from torch_mapirl.errors import ArgumentError, FileFormatError
from torch_mapirl.fitting._fingerprint import check_fingerprint, fit_fingerprint
from torch_mapirl.fitting._records import MAPStatus

__all__ = ["FitState", "Checkpointing", "save_checkpoint", "load_checkpoint", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION"]

#: The ``format`` entry of every checkpoint.
CHECKPOINT_FORMAT = "torch_mapirl.fit_map.checkpoint"
#: The checkpoint version this module writes and reads.
CHECKPOINT_VERSION = 3
_READABLE_VERSIONS = (1, 2, 3)
_ENTRIES = {
    "step": int,
    "history": list,
    "elapsed": (int, float),
    "status": (str, type(None)),
    "reward_model": dict,
    "optimizer": dict,
}


@dataclass
class FitState:
    """Where a fit stands: what a checkpoint holds besides the model and optimizer states.

    Attributes:
        step: Steps taken.
        history: Log posterior after every step, starting with the initial point.
        elapsed: Seconds of fitting (across resumes).
        status: The [`MAPStatus`][torch_mapirl.MAPStatus] value it stopped with, or ``None``.
        kink_steps: Steps the stationarity certificate took off a kink.
        last_step: Length of the last step that moved θ (the certificate's first trial step
            is based on it, so a resumed fit needs it to go on bit for bit).
    """

    step: int = 0
    history: list[float] = field(default_factory=list)
    elapsed: float = 0.0
    status: str | None = None
    kink_steps: int = 0
    last_step: float | None = None


class Checkpointing:
    """The checkpoint policy of one fit: resume from the file if it is there, save on the way and at the end.

    The fit's loop calls [`resume`][] once before any step, [`after_step`][] after every step
    and [`at_end`][] when it stops; it knows nothing of files.

    Args:
        path: The checkpoint file.
        every: Steps between checkpoints.
        posterior: The posterior being fitted.
        optimizer: Its optimizer.
    """

    def __init__(self, path: str | os.PathLike, every: int, posterior: LogPosterior, optimizer) -> None:
        self.path, self.every, self.posterior, self.optimizer = path, every, posterior, optimizer
        # once, before any step: hashing a large MDP at every save would cost, and settings a
        # callback changes mid-fit (a learning-rate schedule) must not make the file foreign
        self.fingerprint = fit_fingerprint(posterior, optimizer)

    def resume(self, max_steps: int) -> FitState:
        """The checkpointed state, loaded into the model and optimizer, or a fresh one without a file.

        A fit that stopped on its step limit is reopened when ``max_steps`` is now larger, and one
        that timed out is reopened always (``status`` becomes ``None``).
        """
        if not os.path.exists(self.path):
            return FitState()
        state = load_checkpoint(self.path, self.posterior, self.optimizer, fingerprint=self.fingerprint)
        timed_out = state.status == MAPStatus.TIMEOUT.value
        stepped_out = state.status == MAPStatus.MAX_STEPS.value and state.step < max_steps
        if timed_out or stepped_out:
            state.status = None  # a step- or time-limited fit asked to go further: continue it
        return state

    def after_step(self, state: FitState, elapsed: float) -> None:
        """Save every ``every`` steps."""
        if state.step % self.every == 0:
            state.elapsed = elapsed
            self.at_end(state)

    def at_end(self, state: FitState) -> None:
        """Save now."""
        save_checkpoint(self.path, self.posterior, self.optimizer, state, fingerprint=self.fingerprint)


def save_checkpoint(
    path: str | os.PathLike,
    posterior: LogPosterior,
    optimizer: torch.optim.Optimizer,
    state: FitState,
    *,
    fingerprint: dict | None = None,
) -> None:
    """Write a checkpoint atomically.

    Args:
        path: The checkpoint file (its folder is created).
        posterior: The posterior being fitted (its reward model's state is saved).
        optimizer: The optimizer (its state is saved).
        state: Step, history, elapsed time and status.
        fingerprint: The fit's `fit_fingerprint`, taken
            when the fit started (computed now when omitted).
    """
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "step": state.step,
        "history": list(state.history),
        "elapsed": state.elapsed,
        "status": state.status,
        "kink_steps": state.kink_steps,
        "last_step": state.last_step,
        "reward_model": posterior.reward_model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "fingerprint": fit_fingerprint(posterior, optimizer) if fingerprint is None else fingerprint,
    }
    atomic_torch_save(with_checksum(payload), path)


def load_checkpoint(
    path: str | os.PathLike,
    posterior: LogPosterior,
    optimizer: torch.optim.Optimizer,
    *,
    fingerprint: dict | None = None,
) -> FitState:
    """Load a checkpoint into the reward model and the optimizer.

    Args:
        path: The checkpoint file.
        posterior: The posterior being fitted; its reward model receives the saved state.
        optimizer: The optimizer; it receives the saved state.
        fingerprint: This fit's fingerprint, taken when it started (computed now when omitted).

    Returns:
        The saved [`FitState`][].

    Raises:
        FileFormatError: The file is empty, damaged, not a checkpoint, of another version, does
            not match its checksum, or holds an entry of the wrong type or value (a non-finite
            weight or history, negative or non-finite elapsed seconds, an unknown status; the
            file and the entry are named).
        ArgumentError: The checkpoint was written by another fit (each differing part — MDP,
            demonstrations, prior, likelihood, reward model, optimizer — is named).
    """
    payload = read_torch_file(path, "fit_map checkpoint", CHECKPOINT_FORMAT, _READABLE_VERSIONS, checksummed_from=3)
    require_entries(payload, _ENTRIES, path, "fit_map checkpoint")
    _check_fields(payload, os.fspath(path))
    statuses = [status.value for status in MAPStatus]
    if payload["status"] is not None and payload["status"] not in statuses:
        raise FileFormatError(
            f"fit_map checkpoint file {os.fspath(path)!r} has status {payload['status']!r}, "
            f"which is none of {statuses}: the file was altered"
        )
    if payload["version"] == 1:
        warn_at_caller(
            f"checkpoint {os.fspath(path)!r} has version 1, which holds no fingerprint of its fit: "
            "it is resumed without checking that it belongs to this problem",
            UserWarning,
        )
    else:
        current = fit_fingerprint(posterior, optimizer) if fingerprint is None else fingerprint
        check_fingerprint(payload.get("fingerprint"), current, os.fspath(path))
    try:
        posterior.reward_model.load_state_dict(payload["reward_model"])
    except (RuntimeError, KeyError) as error:
        raise ArgumentError(f"checkpoint {os.fspath(path)!r} does not fit this reward model: {error}") from error
    try:
        optimizer.load_state_dict(payload["optimizer"])
    except (ValueError, KeyError) as error:
        raise ArgumentError(f"{path} was written by a different optimizer: {error}") from error
    kink_steps = payload.get("kink_steps", 0)  # absent from files written before kink steps
    if isinstance(kink_steps, bool) or not isinstance(kink_steps, int) or not 0 <= kink_steps <= payload["step"]:
        raise FileFormatError(
            f"fit_map checkpoint file {os.fspath(path)!r} has kink_steps {kink_steps!r}, expected an int in "
            f"[0, step={payload['step']}]: the file was altered"
        )
    last_step = payload.get("last_step")
    if last_step is not None and (isinstance(last_step, bool) or not isinstance(last_step, float) or not last_step > 0):
        raise FileFormatError(
            f"fit_map checkpoint file {os.fspath(path)!r} has last_step {last_step!r}, expected None or a float > 0: "
            "the file was altered"
        )
    return FitState(payload["step"], payload["history"], payload["elapsed"], payload["status"], kink_steps, last_step)


def _check_fields(payload: dict, name: str) -> None:
    """Refuse impossible values that a rewritten file could carry with a fresh checksum."""

    def refuse(entry: str, found, expected: str) -> None:
        raise FileFormatError(
            f"fit_map checkpoint file {name!r} entry {entry!r} is {found!r}, expected {expected}: the file was altered"
        )

    step, history, elapsed = payload["step"], payload["history"], payload["elapsed"]
    if isinstance(step, bool) or step < 0:
        refuse("step", step, "an int >= 0")
    bad = [v for v in history if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)]
    if bad:
        refuse("history", bad[0], "a list of finite log posteriors")
    if isinstance(elapsed, bool) or not (math.isfinite(elapsed) and elapsed >= 0):
        refuse("elapsed", elapsed, "finite seconds >= 0")
    for key, value in payload["reward_model"].items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
            refuse(f"reward_model[{key!r}]", "a tensor with a non-finite entry", "finite parameters")
