"""Tiny numpy drawing helpers for ``rgb_array`` rendering (no pygame dependency)."""

from __future__ import annotations

import numpy as np

AGENT = np.array([20, 20, 20], dtype=np.uint8)
GRID_LINE = np.array([150, 150, 150], dtype=np.uint8)


def reward_colors(values: np.ndarray) -> np.ndarray:
    """Map rewards to a white-centred diverging palette: red positive, blue negative.

    Returns:
        ``(n, 3)`` uint8 colours.
    """
    scale = float(np.abs(values).max()) or 1.0
    t = np.clip(values / scale, -1.0, 1.0)[:, None]
    white = np.array([255.0, 255.0, 255.0])
    red = np.array([214.0, 39.0, 40.0])
    blue = np.array([31.0, 119.0, 180.0])
    colors = np.where(t >= 0, white + t * (red - white), white - t * (blue - white))
    return colors.round().astype(np.uint8)


def draw_agent(image: np.ndarray, top: int, left: int, cell: int) -> None:
    """Fill the middle half of a cell with the agent colour."""
    inset = max(1, cell // 4)
    image[top + inset : top + cell - inset, left + inset : left + cell - inset] = AGENT
