"""Command-line types of the reproduction scripts that know the paper's tables."""

from __future__ import annotations

import argparse

from mapirl_paper.paper import TABLE2_COLUMNS

__all__ = ["table2_column"]


def table2_column(text: str) -> tuple[int, int]:
    """An ``argparse`` type: a Table 2 column ``N:M`` (grid side, block side), one of the paper's six.

    Args:
        text: e.g. ``"24:4"``.

    Returns:
        ``(N, M)``.

    Raises:
        argparse.ArgumentTypeError: Not two ints ``N:M``, or not one of the six columns.
    """
    columns = [f"{n}:{m}" for n, m, _ in TABLE2_COLUMNS]
    size, colon, block = text.partition(":")
    if not (colon and size.isdigit() and block.isdigit()) or text not in columns:
        raise argparse.ArgumentTypeError(f"expected a Table 2 column N:M, one of {' '.join(columns)}; got {text!r}")
    return int(size), int(block)
