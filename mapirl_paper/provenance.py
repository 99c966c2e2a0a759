"""Committed data files are checked against the SHA-256 recorded in their PROVENANCE.md."""

from __future__ import annotations

import hashlib
import os

from torch_mapirl.errors import FileFormatError

__all__ = ["check_sha256"]


def check_sha256(path: str | os.PathLike, expected: str, kind: str) -> None:
    """Refuse a data file whose SHA-256 is not the one recorded with it.

    Args:
        path: The file.
        expected: Its recorded SHA-256, hex.
        kind: What it holds, for messages.

    Raises:
        FileNotFoundError: The file does not exist.
        FileFormatError: Its digest differs (the file was altered, truncated or replaced).
    """
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"{kind} file {name!r} does not exist")
    with open(name, "rb") as handle:
        digest = hashlib.sha256(handle.read()).hexdigest()
    if digest != expected:
        raise FileFormatError(f"{kind} file {name!r} has SHA-256 {digest}, not the recorded {expected}")
