"""The file format of [`PosteriorSamples`][torch_mapirl.PosteriorSamples]: what is written and what must be read back.

The checksum proves a file is what was written; these checks catch a file that was rewritten
with a fresh checksum but impossible content (1-D draws, NaN draws, statistics for another
number of chains, a negative step size), naming the field.
"""

from __future__ import annotations

import math
import os

import torch
from torch import Tensor

from torch_mapirl._atomic import atomic_torch_save
from torch_mapirl._reading import read_torch_file, require_entries, with_checksum
from torch_mapirl.errors import FileFormatError

__all__ = ["check_loaded_samples", "read_samples_file", "write_samples_file"]

_FORMAT = "torch_mapirl.PosteriorSamples"
_VERSION = 2  # 2: with a content checksum
_ENTRIES = {
    "samples": Tensor,
    "kernel": str,
    "acceptance": Tensor,
    "divergences": Tensor,
    "step_size": Tensor,
    "elapsed": (int, float),
    "potential_calls": int,
    "cache": (dict, type(None)),
    "warmup_steps": int,
    "seed": (int, type(None)),
    "extra": dict,
}


def write_samples_file(entries: dict, path: str | os.PathLike) -> None:
    """Write the entries of ``_ENTRIES`` with the format, version and checksum, atomically."""
    atomic_torch_save(with_checksum({"format": _FORMAT, "version": _VERSION, **entries}), path)


def read_samples_file(path: str | os.PathLike) -> dict:
    """The checked entries of a file [`write_samples_file`][] wrote (version 1 files have no checksum)."""
    payload = read_torch_file(path, "PosteriorSamples", _FORMAT, (1, _VERSION), checksummed_from=2)
    require_entries(payload, _ENTRIES, path, "PosteriorSamples")
    check_loaded_samples(payload, os.fspath(path))
    return payload


def check_loaded_samples(payload: dict, name: str) -> None:
    """Raise unless the draws and the per-chain statistics of ``payload`` are well formed.

    Args:
        payload: The dict read from the file (entries and types already checked).
        name: The file, for messages.

    Raises:
        FileFormatError: The first malformed field, named.
    """
    samples = payload["samples"]
    if samples.dim() != 3 or not samples.is_floating_point() or 0 in samples.shape:
        _refuse(
            name,
            "samples",
            f"shape {tuple(samples.shape)} and dtype {samples.dtype}",
            "a floating (chains, draws, d) tensor",
        )
    if not bool(torch.isfinite(samples).all()):
        index = tuple(int(i) for i in (~torch.isfinite(samples)).nonzero()[0])
        _refuse(name, "samples", f"{float(samples[index])} at {index}", "finite draws")
    _check_chain_statistics(payload, name, samples.shape[0])
    elapsed = payload["elapsed"]
    if isinstance(elapsed, bool) or not (math.isfinite(elapsed) and elapsed >= 0):
        _refuse(name, "elapsed", repr(elapsed), "finite seconds >= 0")
    for entry in ("potential_calls", "warmup_steps"):
        if isinstance(payload[entry], bool) or payload[entry] < 0:
            _refuse(name, entry, repr(payload[entry]), "an int >= 0")


def _check_chain_statistics(payload: dict, name: str, chains: int) -> None:
    """One acceptance in [0, 1], one divergence count >= 0 and one step size > 0 (or NaN) per chain."""
    for entry in ("acceptance", "divergences", "step_size"):
        value: Tensor = payload[entry]
        if tuple(value.shape) != (chains,):
            _refuse(name, entry, f"shape {tuple(value.shape)}", f"one value per chain, shape ({chains},)")
    acceptance, divergences, step_size = payload["acceptance"], payload["divergences"], payload["step_size"]
    if not bool(((acceptance >= 0) & (acceptance <= 1)).all()):
        _refuse(name, "acceptance", str(acceptance.tolist()), "probabilities in [0, 1]")
    if not bool((divergences >= 0).all()):
        _refuse(name, "divergences", str(divergences.tolist()), "counts >= 0")
    if not bool((torch.isnan(step_size) | (step_size > 0)).all()):
        _refuse(name, "step_size", str(step_size.tolist()), "step sizes > 0 (NaN where a sampler has none)")


def _refuse(name: str, entry: str, found: str, expected: str) -> None:
    raise FileFormatError(
        f"PosteriorSamples file {name!r} entry {entry!r} is {found}, expected {expected}: the file was altered"
    )
