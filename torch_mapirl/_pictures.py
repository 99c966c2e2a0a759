"""Pictures of rewards and policies on a grid, as uint8 RGB arrays (numpy only, no plotting library).

[`GridPictures`][] turns a state reward (and a greedy policy) of an MDP whose states sit on
a grid — the gridworld's cells, the racetrack's locations — into images that
[`TensorBoardLogger`][torch_mapirl.fitting.TensorBoardLogger] writes as image summaries: the learned and the true
reward maps, the greedy policy as arrows, and a posterior's standard deviation map.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["reward_colors", "GridPictures", "color_scale", "with_legend"]

_WHITE = np.array([255.0, 255.0, 255.0])
_RED = np.array([214.0, 39.0, 40.0])
_BLUE = np.array([31.0, 119.0, 180.0])
_OUTSIDE = np.array([40, 40, 40], dtype=np.uint8)
_ARROW = np.array([20, 20, 20], dtype=np.uint8)


def reward_colors(values: np.ndarray) -> np.ndarray:
    """Map values to a white-centred diverging palette: red positive, blue negative.

    Args:
        values: ``(n,)`` values; the largest magnitude gets the full colour.

    Returns:
        ``(n, 3)`` uint8 colours.
    """
    values = np.asarray(values, dtype=np.float64)
    scale = float(np.abs(values).max()) if values.size else 0.0
    t = np.clip(values / (scale or 1.0), -1.0, 1.0)[:, None]
    colors = np.where(t >= 0, _WHITE + t * (_RED - _WHITE), _WHITE - t * (_BLUE - _WHITE))
    return colors.round().astype(np.uint8)


def color_scale(values) -> str:
    """What the colours of [`reward_colors`][] mean for ``values``, in words (the legend's text)."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    scale = float(np.abs(values).max()) if values.size else 0.0
    return f"red = +{scale:.4g}, white = 0, blue = -{scale:.4g} (linear); dark grey: a cell with no state"


def with_legend(image: np.ndarray, cell: int = 12) -> np.ndarray:
    """``image`` with a colour bar on its right: full red at the top, white in the middle, full blue below.

    Black ticks mark +max, 0 and −max; the values they stand for are [`color_scale`][]'s.

    Args:
        image: ``(H, W, 3)`` uint8, e.g. from [`GridPictures.value_map`][].
        cell: Width of the bar in pixels (a gap of half of it separates bar and image).

    Returns:
        ``(H, W + 1.5·cell, 3)`` uint8.
    """
    height = image.shape[0]
    ramp = reward_colors(np.linspace(1.0, -1.0, height))
    bar = np.repeat(ramp[:, None, :], cell, axis=1)
    for row in (0, height // 2, height - 1):
        bar[row, : max(2, cell // 3)] = _ARROW
    gap = np.full((height, max(1, cell // 2), 3), 255, dtype=np.uint8)
    return np.ascontiguousarray(np.concatenate([image, gap, bar], axis=1))


@dataclass(frozen=True)
class GridPictures:
    """Draws per-state values and policies of an MDP whose states live on a grid.

    Attributes:
        rows: Grid rows.
        cols: Grid columns.
        cell_of_state: ``(S,)`` flat grid cell (``row·cols + col``) of each state; several
            states may share a cell (e.g. the racetrack's velocities), whose values are averaged.
        moves: ``(dr, dc)`` of each action for the policy arrows, or ``None`` when actions are
            not moves on the grid (no policy picture then).
        cell: Pixels per grid cell.
    """

    rows: int
    cols: int
    cell_of_state: np.ndarray
    moves: Sequence[tuple[int, int]] | None = None
    cell: int = 12

    def value_map(self, values) -> np.ndarray:
        """``(rows·cell, cols·cell, 3)`` uint8: each cell coloured by the mean value of its states."""
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        total = np.bincount(self.cell_of_state, weights=values, minlength=self.rows * self.cols)
        count = np.bincount(self.cell_of_state, minlength=self.rows * self.cols)
        mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
        colors = reward_colors(mean)
        colors[count == 0] = _OUTSIDE
        image = colors.reshape(self.rows, self.cols, 3)
        return np.ascontiguousarray(np.repeat(np.repeat(image, self.cell, axis=0), self.cell, axis=1))

    def policy_map(self, policy, values=None) -> np.ndarray | None:
        """The greedy policy as one arrow per cell over the value map (``None`` without moves).

        Args:
            policy (np.ndarray | Tensor): ``(S,)`` actions; with several states per cell the first one's is drawn.
            values (np.ndarray | Tensor | None): Optional ``(S,)`` values for the background (white otherwise).
        """
        if self.moves is None:
            return None
        policy = np.asarray(policy, dtype=np.int64).reshape(-1)
        if values is None:
            image = np.full((self.rows * self.cell, self.cols * self.cell, 3), 255, dtype=np.uint8)
        else:
            image = self.value_map(values)
        drawn = np.zeros(self.rows * self.cols, dtype=bool)
        for state, flat in enumerate(self.cell_of_state):
            if drawn[flat]:
                continue
            drawn[flat] = True
            row, col = divmod(int(flat), self.cols)
            self._arrow(image, row * self.cell, col * self.cell, self.moves[int(policy[state])])
        return image

    def _arrow(self, image: np.ndarray, top: int, left: int, move: tuple[int, int]) -> None:
        """A shaft from the cell centre toward ``move`` and a square head at its tip."""
        c = self.cell // 2
        dr, dc = move
        length = max(2, self.cell // 2 - 1)
        for k in range(length):
            image[top + c + dr * k, left + c + dc * k] = _ARROW
        tip_r, tip_c = top + c + dr * (length - 1), left + c + dc * (length - 1)
        image[max(tip_r - 1, top) : tip_r + 2, max(tip_c - 1, left) : tip_c + 2] = _ARROW
