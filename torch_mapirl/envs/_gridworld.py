r"""The N×N region gridworld of Table 2 (Abbeel & Ng 2004 style; docs/math.md, The gridworld of Table 2).

State ``s = row·N + col``; actions 0..3 = north (row − 1), south, west (col − 1), east. With
probability ``1 − slip`` the intended move happens; with probability ``slip`` the agent moves in
a direction drawn uniformly from all four, the intended one included, so with slip 0.3 the
intended cell gets 0.775 and each other direction 0.075 (the authors' ``gridworld.m``). A move
off the grid leaves the agent in place. Features are indicators of non-overlapping M×M blocks
(``d = ⌈N/M⌉²``), kept sparse; α is uniform over all N² states.
"""

from __future__ import annotations

import numpy as np
import torch

from torch_mapirl._arguments import check_int
from torch_mapirl._pictures import GridPictures
from torch_mapirl.envs import _render as render
from torch_mapirl.envs._base import TabularEnv
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP, csr
from torch_mapirl.priors import sample_truncated_normal

__all__ = ["gridworld_mdp", "gridworld_pictures", "GridWorldEnv", "sample_gridworld_weights", "ACTION_NAMES", "MOVES"]

ACTION_NAMES = ("north", "south", "west", "east")
#: (row, col) displacement of each action.
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


def gridworld_mdp(
    size: int = 24,
    block: int = 4,
    slip: float = 0.3,
    discount: float = 0.99,
    *,
    sparse: bool = True,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> TabularMDP:
    """Build the gridworld as a [`TabularMDP`][] with sparse block features.

    Args:
        size: N, the grid side.
        block: M, the feature block side (N/M blocks per side, rounded up).
        slip: Probability that the move is replaced by a uniformly random direction.
        discount: γ.
        sparse: Store transitions as CSR (the default; 5 non-zeros per row at most) or dense.
        dtype: float32 or float64.
        device: Torch device.

    Returns:
        The MDP; ``mdp.features`` is a CSR ``(N², ⌈N/M⌉²)`` block-indicator matrix.
    """
    size = check_int(size, "size")
    block = check_int(block, "block")
    if block > size:
        raise ArgumentError(f"block must be <= size; got block={block}, size={size}")
    if isinstance(slip, bool) or not (0.0 <= float(slip) <= 1.0):
        raise ArgumentError(f"slip must lie in [0, 1]; got {slip!r}")
    S, A = size * size, len(MOVES)
    rows_of_cell, cols_of_cell = torch.div(torch.arange(S), size, rounding_mode="floor"), torch.arange(S) % size
    destination = torch.stack(
        [(rows_of_cell + dr).clamp(0, size - 1) * size + (cols_of_cell + dc).clamp(0, size - 1) for dr, dc in MOVES]
    )  # (direction, S)
    states = torch.arange(S)
    rows, cols, vals = [], [], []
    for action in range(A):
        for direction in range(A):
            p = float(slip) / A + (1.0 - float(slip) if direction == action else 0.0)
            if p > 0:
                rows.append(action * S + states)
                cols.append(destination[direction])
                vals.append(torch.full((S,), p, dtype=torch.float64))
    matrix = csr.csr_from_coo(torch.cat(rows), torch.cat(cols), torch.cat(vals), (A * S, S))
    per_side = -(-size // block)
    feature_of = torch.div(rows_of_cell, block, rounding_mode="floor") * per_side + torch.div(
        cols_of_cell, block, rounding_mode="floor"
    )
    features = csr.csr_from_coo(states, feature_of, torch.ones(S, dtype=torch.float64), (S, per_side * per_side))
    transitions = matrix if sparse else matrix.to_dense().view(A, S, S).transpose(0, 1)
    return TabularMDP(transitions, discount, None, features).to(device=device, dtype=dtype)


def gridworld_pictures(size: int, *, cell: int = 12) -> GridPictures:
    """Pictures of the ``size × size`` gridworld's rewards and policies (for TensorBoard).

    Args:
        size: N, the grid side.
        cell: Pixels per cell.

    Returns:
        A `GridPictures` with arrows for the four moves.
    """
    size = check_int(size, "size")
    return GridPictures(size, size, np.arange(size * size), MOVES, cell)


def sample_gridworld_weights(
    num_features: int,
    generator: torch.Generator,
    *,
    std: float = 0.1,
    bound: float = 1.0,
    mode: str = "reject",
    dtype: torch.dtype = torch.float64,
) -> torch.Tensor:
    """Draw true block weights ``w_i ∼ N(0, std²)`` truncated to ``|w_i| ≤ bound`` (Table 2's setting).

    See docs/math.md, The gridworld of Table 2. ``std = 0.1`` is a standard deviation: Table 2's
    error scale ≈ 0.1·√d supports it over the paper's literal "variance 0.1" (docs/math.md, Gaussian).
    """
    return sample_truncated_normal(
        (num_features,), 0.0, std, -bound, bound, generator=generator, mode=mode, dtype=dtype
    )


class GridWorldEnv(TabularEnv):
    """Gymnasium view of [`gridworld_mdp`][] (id ``torch_mapirl/GridWorld-v0``).

    Args:
        size: N.
        block: M.
        slip: Slip probability.
        discount: γ of the underlying model.
        weights (Tensor | None): ``(d,)`` block weights of the state reward ``r = Φ w``. When omitted they are
            drawn from the paper's truncated Gaussian with ``weight_seed``.
        weight_seed: Seed for the drawn weights.
        render_mode: ``None``, ``"ansi"`` or ``"rgb_array"``.
    """

    def __init__(
        self,
        size: int = 24,
        block: int = 4,
        slip: float = 0.3,
        discount: float = 0.99,
        weights=None,
        weight_seed: int = 0,
        render_mode: str | None = None,
    ) -> None:
        mdp = gridworld_mdp(size, block, slip, discount)
        if weights is None:
            weights = sample_gridworld_weights(mdp.num_features, torch.Generator().manual_seed(weight_seed))
        try:
            self.weights = torch.as_tensor(weights, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as error:
            raise ArgumentError(
                f"weights must be {mdp.num_features} numbers, one per block feature (or None to draw them); "
                f"got {weights!r}"
            ) from error
        if tuple(self.weights.shape) != (mdp.num_features,):
            raise ArgumentError(
                f"weights must be {mdp.num_features} numbers, one per block feature; got shape "
                f"{tuple(self.weights.shape)}"
            )
        bad = (~torch.isfinite(self.weights)).nonzero()
        if bad.shape[0]:
            k = int(bad[0, 0])
            raise ArgumentError(f"weights[{k}] = {float(self.weights[k])} is not finite")
        self.size, self.block = size, block
        super().__init__(mdp, mdp.linear_reward(self.weights), render_mode)

    def _render_ansi(self) -> str:
        row, col = divmod(self.s, self.size)
        lines = []
        for r in range(self.size):
            lines.append("".join("A" if (r, c) == (row, col) else "." for c in range(self.size)))
        last = "" if self.lastaction is None else f"last action: {ACTION_NAMES[self.lastaction]}\n"
        return "\n".join(lines) + "\n" + last

    def _render_rgb(self) -> np.ndarray:
        n = self.size
        cell = max(4, min(24, 768 // n))
        colors = render.reward_colors(self.reward[:, 0]).reshape(n, n, 3)
        image = np.repeat(np.repeat(colors, cell, axis=0), cell, axis=1)
        image[:: cell * self.block, :] = render.GRID_LINE
        image[:, :: cell * self.block] = render.GRID_LINE
        row, col = divmod(self.s, n)
        render.draw_agent(image, row * cell, col * cell, cell)
        return np.ascontiguousarray(image)
