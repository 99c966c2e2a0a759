"""Reading the files the library writes, with errors that name the file and the problem.

Every ``torch.save`` file of the library (demonstrations, fit checkpoints, posterior draws) is a
dict with a ``format`` and a ``version`` entry, read with ``weights_only=True``. ``torch.load``
answers a damaged file with whatever its parser hits first (``OSError: [Errno 22]``, a miniz
``RuntimeError``, ``EOFError: ''``, a page of weights-only advice for a pickle): here each case
becomes a [`FileFormatError`][torch_mapirl.errors.FileFormatError] that says which file, what kind it was
expected to be, and what is wrong with it.
"""

from __future__ import annotations

import hashlib
import json
import os

import torch

from torch_mapirl.errors import FileFormatError

__all__ = [
    "read_torch_file",
    "require_entries",
    "read_text_file",
    "read_json_file",
    "content_checksum",
    "with_checksum",
]

#: The entry of a library file that holds the SHA-256 of everything else in it.
CHECKSUM_ENTRY = "checksum"


def content_checksum(payload: dict) -> str:
    """SHA-256 of a file's content, canonically: every entry but the checksum, in sorted order.

    Tensors contribute their dtype, shape and raw bytes; floats their exact hex form; dicts
    their entries sorted by key; so equal content gives an equal digest however it was built,
    and one flipped bit of any value changes it.

    Args:
        payload: The dict a library file holds.

    Returns:
        The hex digest.
    """
    digest = hashlib.sha256()
    _feed(digest, {key: value for key, value in payload.items() if key != CHECKSUM_ENTRY})
    return digest.hexdigest()


def with_checksum(payload: dict) -> dict:
    """``payload`` with its [`content_checksum`][] under ``"checksum"`` (what writers save)."""
    return {**payload, CHECKSUM_ENTRY: content_checksum(payload)}


def _feed(digest, value) -> None:
    if isinstance(value, torch.Tensor):
        flat = value.detach().cpu().contiguous().reshape(-1)
        digest.update(f"T{value.dtype}{tuple(value.shape)}".encode())
        digest.update(flat.view(torch.uint8).numpy().tobytes() if flat.numel() else b"")
    elif isinstance(value, dict):
        digest.update(b"{")
        for key in sorted(value, key=repr):
            _feed(digest, key)
            _feed(digest, value[key])
        digest.update(b"}")
    elif isinstance(value, (list, tuple)):
        digest.update(b"[" if isinstance(value, list) else b"(")
        for item in value:
            _feed(digest, item)
        digest.update(b"]")
    elif isinstance(value, float):
        digest.update(b"f" + value.hex().encode())
    else:  # int, bool, str, None: their repr is exact
        digest.update(f"{type(value).__name__}:{value!r};".encode())


def read_torch_file(
    path: str | os.PathLike, kind: str, file_format: str, versions, *, checksummed_from: int | None = None
) -> dict:
    """Load a ``torch.save`` dict of the library and check its format, version and checksum.

    Args:
        path: The file.
        kind: What the file should hold, for messages (e.g. ``"fit_map checkpoint"``).
        file_format: The expected ``format`` entry.
        versions (Collection[int]): The ``version`` entries this reader understands.
        checksummed_from: The first version written with a content checksum: such files must
            carry one, and it must match their content (older versions are read without).

    Returns:
        The dict (tensors on the CPU).

    Raises:
        FileNotFoundError: The file does not exist (the path is named).
        FileFormatError: The file is empty, truncated, corrupted, not a torch file, a pickle of
            arbitrary objects, another kind of file, or another version; or its content does not
            match its checksum (a value was altered), or a checksummed version lacks one.
    """
    name = _existing(path, kind)
    if os.path.isdir(name):
        raise FileFormatError(f"{kind} file {name!r} is a directory")
    if os.path.getsize(name) == 0:
        raise FileFormatError(f"{kind} file {name!r} is empty (0 bytes): it was never written completely")
    try:
        payload = torch.load(name, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for truncated or foreign files
        raise FileFormatError(
            f"{kind} file {name!r} is unreadable — truncated, corrupted, or not a file torch_mapirl wrote "
            f"({type(error).__name__}: {_first_line(error)})"
        ) from error
    if not isinstance(payload, dict) or payload.get("format") != file_format:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise FileFormatError(f"{name!r} is not a {kind} file (format {found!r}, expected {file_format!r})")
    if payload.get("version") not in tuple(versions):
        raise FileFormatError(
            f"{kind} file {name!r} has version {payload.get('version')!r}; this torch_mapirl reads {tuple(versions)}"
        )
    _check_checksum(payload, name, kind, checksummed_from)
    return payload


def _check_checksum(payload: dict, name: str, kind: str, checksummed_from: int | None) -> None:
    recorded = payload.get(CHECKSUM_ENTRY)
    if recorded is None:
        if checksummed_from is not None and payload["version"] >= checksummed_from:
            raise FileFormatError(
                f"{kind} file {name!r} (version {payload['version']}) has no {CHECKSUM_ENTRY!r} entry: "
                "it was altered or written by something else"
            )
        return
    if recorded != content_checksum(payload):
        raise FileFormatError(
            f"{kind} file {name!r} does not match its content checksum: a value in it was altered or damaged "
            "after it was written"
        )


def require_entries(payload: dict, entries: dict[str, type | tuple[type, ...]], path, kind: str) -> None:
    """Check that ``payload`` has every entry, each of the expected type.

    Args:
        payload: A dict from [`read_torch_file`][].
        entries: ``{name: type or tuple of types}``.
        path (str | os.PathLike): The file, for messages.
        kind: What the file holds, for messages.

    Raises:
        FileFormatError: An entry is missing or has another type (the first one is named).
    """
    for entry, expected in entries.items():
        if entry not in payload:
            raise FileFormatError(
                f"{kind} file {os.fspath(path)!r} has no {entry!r} entry: it is damaged or incomplete"
            )
        if not isinstance(payload[entry], expected):
            names = expected.__name__ if isinstance(expected, type) else " or ".join(t.__name__ for t in expected)
            raise FileFormatError(
                f"{kind} file {os.fspath(path)!r} entry {entry!r} is a {type(payload[entry]).__name__}, "
                f"expected {names}: the file was altered"
            )


def read_text_file(path: str | os.PathLike, kind: str) -> str:
    """Read a UTF-8 text file.

    Args:
        path: The file.
        kind: What it should hold, for messages (e.g. ``"racetrack map"``).

    Returns:
        Its text.

    Raises:
        FileNotFoundError: It does not exist.
        FileFormatError: It is not UTF-8 text (e.g. a binary file), naming the first bad byte.
    """
    name = _existing(path, kind)
    with open(name, "rb") as handle:
        data = handle.read()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise FileFormatError(
            f"{kind} file {name!r} is not UTF-8 text: byte {data[error.start]:#04x} at offset {error.start} "
            "(is it a binary file?)"
        ) from error


def read_json_file(path: str | os.PathLike, kind: str):
    """Read a JSON file (a study's finished result, a summary).

    Args:
        path: The file.
        kind: What it should hold, for messages.

    Returns:
        (object): The parsed value.

    Raises:
        FileNotFoundError: It does not exist.
        FileFormatError: It is not valid JSON (the line and column are named).
    """
    text = read_text_file(path, kind)
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise FileFormatError(
            f"{kind} file {os.fspath(path)!r} is not valid JSON ({error.msg} at line {error.lineno}, column "
            f"{error.colno})"
        ) from error


def _existing(path, kind: str) -> str:
    """``path`` as a string, or ``FileNotFoundError`` naming the kind of file expected."""
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"{kind} file {name!r} does not exist")
    return name


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return text[0][:200] if text else "no message"
