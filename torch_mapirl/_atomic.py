"""Atomic file writes: a temporary file in the target's folder, then a rename.

A reader (or a resumed run) therefore sees either the old file or the complete new one, never a
half-written file, even when the process is killed mid-write.

The temporary file is named ``.<target>.<pid>.<random>.partial`` beside the target: hidden, and
unmistakably a piece of that target. A process killed mid-write (``kill -9`` skips every
clean-up) leaves one behind; the next write of the same target removes those whose writing
process is gone (on this machine), so they never pile up and a live writer's file is never
touched.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from collections.abc import Callable

import torch

__all__ = [
    "atomic_write",
    "atomic_create_text",
    "atomic_torch_save",
    "atomic_write_text",
    "atomic_write_csv",
    "remove_stale_partials",
]

_PARTIAL = ".partial"


def remove_stale_partials(directory: str, prefix: str) -> list[str]:
    """Delete ``<prefix><pid>.*.partial`` files in ``directory`` whose process ``pid`` is gone.

    Args:
        directory: The target's folder.
        prefix: ``".<target name>."``.

    Returns:
        The removed paths.
    """
    removed = []
    for name in os.listdir(directory):
        if not (name.startswith(prefix) and name.endswith(_PARTIAL)):
            continue
        pid = name[len(prefix) :].split(".", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            try:
                os.unlink(os.path.join(directory, name))
                removed.append(os.path.join(directory, name))
            except FileNotFoundError:  # another writer cleaned it first
                pass
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _complete_temporary(path: str | os.PathLike, write: Callable, mode: str) -> str:
    """A complete, closed temporary file beside ``path`` holding what ``write(stream)`` wrote.

    The caller moves it into place (or removes it); it is removed here if writing fails.
    """
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as error:
        raise type(error)(error.errno, f"cannot create the folder of {os.fspath(path)!r}: {error.strerror}") from error
    prefix = f".{os.path.basename(path)}."
    remove_stale_partials(directory, prefix)
    handle, temporary = tempfile.mkstemp(dir=directory, prefix=f"{prefix}{os.getpid()}.", suffix=_PARTIAL)
    try:
        with os.fdopen(handle, mode) as stream:
            write(stream)
        # mkstemp creates 0600; give the file the permissions a plain open() would have
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
    except BaseException:
        os.unlink(temporary)
        raise
    return temporary


def atomic_write(path: str | os.PathLike, write: Callable, mode: str = "wb") -> None:
    """Call ``write(stream)`` on a temporary file next to ``path`` and rename it into place."""
    temporary = _complete_temporary(path, write, mode)
    try:
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def atomic_create_text(path: str | os.PathLike, text: str) -> bool:
    """Write text atomically unless ``path`` exists; of two racing writers exactly one wins.

    The complete temporary file is hard-linked to ``path``, which fails when ``path`` exists, so
    the winner's file appears whole and the loser's text is dropped.

    Returns:
        Whether this call created ``path``.
    """
    temporary = _complete_temporary(path, lambda stream: stream.write(text), "w")
    try:
        os.link(temporary, path)
    except FileExistsError:
        return False
    finally:
        os.unlink(temporary)
    return True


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
