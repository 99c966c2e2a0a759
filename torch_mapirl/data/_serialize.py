"""The on-disk format of demonstrations: one ``torch.save`` dict, readable with ``weights_only=True``.

The dict holds ``format`` (``"torch_mapirl.Demonstrations"``), ``version`` (2), the padded
``states``, ``actions``, ``lengths`` and ``units`` tensors on the CPU, exactly as the container
stores them, and a ``checksum`` of that content (version 1 files, without one, and version 2
files, without units, are still read: each trajectory is then its own unit).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from torch import Tensor

from torch_mapirl._atomic import atomic_torch_save
from torch_mapirl._reading import read_torch_file, require_entries, with_checksum

if TYPE_CHECKING:
    from torch_mapirl.data._types import Demonstrations

__all__ = ["FORMAT", "VERSION", "save", "load_padded"]

FORMAT = "torch_mapirl.Demonstrations"
VERSION = 3  # 2: with a content checksum; 3: with the trajectories' units


def save(demonstrations: Demonstrations, path: str | os.PathLike) -> None:
    """Write demonstrations to ``path`` atomically (temp file + rename).

    Args:
        demonstrations: The data to write.
        path: Destination file.
    """
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "states": demonstrations.states.cpu(),
        "actions": demonstrations.actions.cpu(),
        "lengths": demonstrations.lengths.cpu(),
        "units": demonstrations.units.cpu(),
    }
    atomic_torch_save(with_checksum(payload), path)


def load_padded(path: str | os.PathLike) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """Read the tensors written by [`save`][] (``torch.load(weights_only=True)``).

    Args:
        path: A file written by [`save`][].

    Returns:
        ``(states, actions, lengths, units)``: the padded ``(M, H_max)`` tensors, the ``(M,)``
        lengths and units (``None`` in a file older than version 3), unvalidated; pass them to
        ``Demonstrations(states, actions, lengths=lengths, units=units)``.

    Raises:
        FileNotFoundError: The file does not exist.
        FileFormatError: The file is empty, damaged, of another kind or version, lacks an
            entry, or does not match its checksum (the file and the problem are named).
    """
    payload = read_torch_file(path, "demonstrations", FORMAT, (1, 2, VERSION), checksummed_from=2)
    entries = {"states": Tensor, "actions": Tensor, "lengths": Tensor}
    if payload["version"] >= 3:
        entries["units"] = Tensor
    require_entries(payload, entries, path, "demonstrations")
    return payload["states"], payload["actions"], payload["lengths"], payload.get("units")
