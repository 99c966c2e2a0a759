"""Atomic file writes: a temporary file in the target's folder, then a rename.

A reader (or a resumed run) therefore sees either the old file or the complete new one, never a
half-written file, even when the process is killed mid-write.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from collections.abc import Callable

import torch

__all__ = ["atomic_write", "atomic_torch_save", "atomic_write_text", "atomic_write_csv"]


def atomic_write(path: str | os.PathLike, write: Callable, mode: str = "wb") -> None:
    """Call ``write(stream)`` on a temporary file next to ``path`` and rename it into place."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=directory, suffix=".tmp")
    try:
        with os.fdopen(handle, mode) as stream:
            write(stream)
        # mkstemp creates 0600; give the file the permissions a plain open() would have
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def atomic_torch_save(payload, path: str | os.PathLike) -> None:
    """``torch.save`` atomically."""
    atomic_write(path, lambda stream: torch.save(payload, stream))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write text atomically."""
    atomic_write(path, lambda stream: stream.write(text), mode="w")


def atomic_write_csv(path: str | os.PathLike, rows: list[dict], columns) -> None:
    """Write dict rows as CSV with a header (``columns`` in order) atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())
