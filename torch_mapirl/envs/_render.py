"""Tiny numpy drawing helpers for ``rgb_array`` rendering (no pygame dependency)."""

from __future__ import annotations

import numpy as np

from torch_mapirl._pictures import reward_colors

__all__ = ["reward_colors", "draw_agent", "AGENT", "GRID_LINE"]

AGENT = np.array([20, 20, 20], dtype=np.uint8)
GRID_LINE = np.array([150, 150, 150], dtype=np.uint8)


def draw_agent(image: np.ndarray, top: int, left: int, cell: int) -> None:
    """Fill the middle half of a cell with the agent colour."""
    inset = max(1, cell // 4)
    image[top + inset : top + cell - inset, left + inset : left + cell - inset] = AGENT
