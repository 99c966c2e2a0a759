r"""The car-race domain of Tables 3–4 (SPEC §7.3; modified from Boularias & Chaib-draa 2010).

The track is an ASCII map (``envs/maps/racetrack.txt`` by default) whose location cells are
on-track ``.``, start ``S`` (on-track), goal ``G`` and off-track ``#`` (shaded, enterable);
``x`` marks grid cells that are *not* locations ("outside the racetrack"). The paper's map
has 350 locations; a state is (location, velocity) with ``v_x, v_y ∈ {0, 1, 2}`` (x to the
right, y down the rows), so 350 × 9 = 3150 states, ``s = location·9 + 3·v_x + v_y``.

Actions: 0 increase v_x, 1 decrease v_x, 2 increase v_y, 3 decrease v_y, 4 keep (clipped to
{0, 1, 2}). The control succeeds with probability 0.9 when the current net velocity
``v_x² + v_y²`` is zero or low (≤ 2) and 0.6 when it is high; a failed control keeps the
velocity. The car then moves by the new velocity; if it would land outside the racetrack it
stays where it was with velocity 0. Goal states return to the start distribution
(``goal="reset"``, SPEC option B, the default) or are absorbing (``goal="absorbing"``, option A).

Features (state-only): goal location; off-track location; on-track (non-goal) with zero, low or
high net velocity, in that order. γ = 0.99; episodes start on an ``S`` cell at velocity 0.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from torch_mapirl.envs import _render
from torch_mapirl.envs.base import TabularEnv
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import _sparse
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = ["racetrack_mdp", "RaceTrack", "RaceTrackEnv", "load_track", "episode_statistics", "sample_episodes",
           "render_track", "ACTION_NAMES", "FEATURE_NAMES", "STATISTICS", "SLOW_EXPERT", "FAST_EXPERT", "DEFAULT_MAP"]

ACTION_NAMES = ("increase v_x", "decrease v_x", "increase v_y", "decrease v_y", "keep")
#: (Δv_x, Δv_y) of each action.
ACTION_DELTAS = ((1, 0), (-1, 0), (0, 1), (0, -1), (0, 0))
FEATURE_NAMES = ("goal", "off-track", "zero", "low", "high")
#: The paper's expert weights (Table 3 and §4.3).
SLOW_EXPERT = (1.0, -0.1, 0.0, 0.1, 0.0)
FAST_EXPERT = (1.0, 0.0, 0.0, 0.0, 0.1)
DEFAULT_MAP = os.path.join(os.path.dirname(__file__), "maps", "racetrack.txt")
VELOCITIES = 3
CELL_KINDS = {".": "track", "S": "start", "G": "goal", "#": "off"}
#: Table 4's per-episode statistics, in its column order.
STATISTICS = ("steps_to_goal", "steps_offtrack", "steps_ontrack", "steps_zero", "steps_low", "steps_high")


@dataclass(frozen=True)
class RaceTrack:
    """A parsed track.

    Attributes:
        rows: Grid rows (including ``x`` cells).
        cols: Grid columns.
        cells: ``(L, 2)`` (row, col) of each location, in row-major order.
        kinds: ``(L,)`` the character of each location (``.``, ``S``, ``G``, ``#``).
        index: ``(rows, cols)`` location index of each grid cell, −1 outside the racetrack.
    """

    rows: int
    cols: int
    cells: np.ndarray
    kinds: np.ndarray
    index: np.ndarray

    @property
    def num_locations(self) -> int:
        return len(self.cells)


def load_track(source: str | os.PathLike | None = None) -> RaceTrack:
    """Parse a map file (or, when ``source`` contains a newline, map text).

    Lines starting with ``;`` are comments. All rows must have equal length.

    Raises:
        ArgumentError: Unknown characters, ragged rows, or no start or goal cell.
    """
    if source is None:
        source = DEFAULT_MAP
    if isinstance(source, str) and "\n" in source:
        text = source
    else:
        with open(source) as handle:
            text = handle.read()
    lines = [line.rstrip("\n") for line in text.splitlines() if line.strip() and not line.startswith(";")]
    if not lines:
        raise ArgumentError("the racetrack map has no rows")
    width = len(lines[0])
    for number, line in enumerate(lines):
        if len(line) != width:
            raise ArgumentError(f"racetrack map row {number} has {len(line)} cells, expected {width}")
        bad = sorted(set(line) - set(CELL_KINDS) - {"x"})
        if bad:
            raise ArgumentError(f"racetrack map row {number} has unknown cell {bad[0]!r}; "
                                f"allowed: '.', 'S', 'G', '#', 'x'")
    grid = np.array([list(line) for line in lines])
    index = -np.ones(grid.shape, dtype=np.int64)
    located = np.argwhere(grid != "x")
    index[located[:, 0], located[:, 1]] = np.arange(len(located))
    kinds = grid[located[:, 0], located[:, 1]]
    for needed, name in (("S", "start"), ("G", "goal")):
        if not (kinds == needed).any():
            raise ArgumentError(f"the racetrack map has no {name} cell {needed!r}")
    return RaceTrack(len(lines), width, located, kinds, index)


def _net(vx: int, vy: int) -> int:
    return vx * vx + vy * vy


def racetrack_mdp(
    track: RaceTrack | str | os.PathLike | None = None,
    *,
    goal: str = "reset",
    low_success: float = 0.9,
    high_success: float = 0.6,
    discount: float = 0.99,
    dtype: torch.dtype = torch.float64,
) -> TabularMDP:
    """Build the racetrack as a sparse :class:`TabularMDP` with the 5 features.

    Args:
        track: A :class:`RaceTrack`, a map path or map text; the default map when omitted.
        goal: ``"reset"`` (default: a goal state returns to the start distribution, SPEC option
            B, the option under which the default map matches Table 4's fast expert) or
            ``"absorbing"`` (option A).
        low_success: Control success at zero or low net velocity.
        high_success: Control success at high net velocity.
        discount: γ.
        dtype: float32 or float64.

    Returns:
        The MDP; ``initial`` is uniform over start cells at velocity 0.
    """
    if not isinstance(track, RaceTrack):
        track = load_track(track)
    if goal not in ("absorbing", "reset"):
        raise ArgumentError(f"goal must be 'absorbing' or 'reset'; got {goal!r}")
    for name, p in (("low_success", low_success), ("high_success", high_success)):
        if isinstance(p, bool) or not 0.0 <= float(p) <= 1.0:
            raise ArgumentError(f"{name} must lie in [0, 1]; got {p!r}")
    L, V, A = track.num_locations, VELOCITIES, len(ACTION_DELTAS)
    S = L * V * V
    initial = np.zeros(S)
    starts = np.flatnonzero(track.kinds == "S")
    initial[starts * V * V] = 1.0 / len(starts)
    rows, cols, vals = [], [], []
    for loc in range(L):
        r, c = track.cells[loc]
        for vx in range(V):
            for vy in range(V):
                s = loc * V * V + vx * V + vy
                for a, (dx, dy) in enumerate(ACTION_DELTAS):
                    if track.kinds[loc] == "G":
                        if goal == "absorbing":
                            rows.append(a * S + s), cols.append(s), vals.append(1.0)
                        else:
                            for start in np.flatnonzero(initial):
                                rows.append(a * S + s), cols.append(int(start)), vals.append(float(initial[start]))
                        continue
                    p = float(high_success if _net(vx, vy) > 2 else low_success)
                    tried = (min(max(vx + dx, 0), V - 1), min(max(vy + dy, 0), V - 1))
                    outcomes = {}
                    for (nvx, nvy), q in ((tried, p), ((vx, vy), 1.0 - p)):
                        if q == 0:
                            continue
                        nr, nc = r + nvy, c + nvx
                        inside = 0 <= nr < track.rows and 0 <= nc < track.cols and track.index[nr, nc] >= 0
                        target = track.index[nr, nc] * V * V + nvx * V + nvy if inside else loc * V * V
                        outcomes[int(target)] = outcomes.get(int(target), 0.0) + q
                    for target, q in outcomes.items():
                        rows.append(a * S + s), cols.append(target), vals.append(q)
    matrix = _sparse.csr_from_coo(torch.tensor(rows), torch.tensor(cols), torch.tensor(vals, dtype=torch.float64),
                                  (A * S, S))
    features = torch.zeros(S, len(FEATURE_NAMES), dtype=torch.float64)
    for loc in range(L):
        for vx in range(V):
            for vy in range(V):
                s = loc * V * V + vx * V + vy
                kind = track.kinds[loc]
                if kind == "G":
                    features[s, 0] = 1.0
                elif kind == "#":
                    features[s, 1] = 1.0
                else:
                    net = _net(vx, vy)
                    features[s, 2 if net == 0 else 3 if net <= 2 else 4] = 1.0
    return TabularMDP(matrix, discount, torch.tensor(initial), features).to(dtype=dtype)


class RaceTrackEnv(TabularEnv):
    """Gymnasium view of :func:`racetrack_mdp` (id ``torch_mapirl/RaceTrack-v0``).

    Episodes terminate on reaching a goal cell (the statistics of Table 4 run start to goal).

    Args:
        weights: ``(5,)`` feature weights of the reward (default: the fast expert's).
        track: Map path or text (default map when omitted).
        goal: Goal handling of the model (``"absorbing"`` or ``"reset"``).
        render_mode: ``None``, ``"ansi"`` or ``"rgb_array"``.
    """

    def __init__(self, weights=FAST_EXPERT, track=None, goal: str = "reset", render_mode: str | None = None):
        self.track = track if isinstance(track, RaceTrack) else load_track(track)
        mdp = racetrack_mdp(self.track, goal=goal)
        self.weights = torch.as_tensor(weights, dtype=torch.float64)
        super().__init__(mdp, mdp.linear_reward(self.weights), render_mode)
        goal_states = set(np.flatnonzero(self.mdp.features[:, 0].numpy() > 0).tolist())
        # terminate on entering a goal cell (the table's "steps to goal" end there)
        for s in self.P:
            for a in self.P[s]:
                self.P[s][a] = [(p, t, r, t in goal_states) for p, t, r, _ in self.P[s][a]]

    def decode(self, state: int) -> tuple[int, int, int, int]:
        """``(row, col, v_x, v_y)`` of a state."""
        loc, velocity = divmod(int(state), VELOCITIES * VELOCITIES)
        r, c = self.track.cells[loc]
        return int(r), int(c), velocity // VELOCITIES, velocity % VELOCITIES

    def _render_ansi(self) -> str:
        r0, c0, vx, vy = self.decode(self.s)
        lines = []
        for r in range(self.track.rows):
            row = []
            for c in range(self.track.cols):
                loc = self.track.index[r, c]
                row.append("A" if (r, c) == (r0, c0) else (" " if loc < 0 else self.track.kinds[loc]))
            lines.append("".join(row))
        last = "" if self.lastaction is None else f", last action: {ACTION_NAMES[self.lastaction]}"
        return "\n".join(lines) + f"\nvelocity ({vx}, {vy}){last}\n"

    def _render_rgb(self) -> np.ndarray:
        return render_track(self.track, [self.decode(self.s)[:2]])


_COLORS = {"x": (40, 40, 40), ".": (245, 245, 245), "S": (120, 200, 120), "G": (240, 200, 60), "#": (150, 170, 150)}


def render_track(track: RaceTrack, path: list[tuple[int, int]], cell: int = 16) -> np.ndarray:
    """An RGB image of the track with the car's cells along ``path`` (the last one drawn as the car).

    Returns:
        ``(rows·cell, cols·cell, 3)`` uint8.
    """
    image = np.zeros((track.rows * cell, track.cols * cell, 3), dtype=np.uint8)
    for r in range(track.rows):
        for c in range(track.cols):
            loc = track.index[r, c]
            color = _COLORS["x" if loc < 0 else track.kinds[loc]]
            image[r * cell:(r + 1) * cell, c * cell:(c + 1) * cell] = color
    image[::cell, :] = _render.GRID_LINE
    image[:, ::cell] = _render.GRID_LINE
    inset = max(1, cell // 3)
    for r, c in path[:-1]:
        image[r * cell + inset:(r + 1) * cell - inset, c * cell + inset:(c + 1) * cell - inset] = (200, 60, 60)
    if path:
        _render.draw_agent(image, path[-1][0] * cell, path[-1][1] * cell, cell)
    return np.ascontiguousarray(image)


def _goal_mask(mdp: TabularMDP) -> torch.Tensor:
    return mdp.features[:, 0] > 0


def episode_statistics(mdp: TabularMDP, policy: torch.Tensor, *, max_steps: int = 500) -> dict[str, float]:
    r"""Expected per-episode counts of Table 4 for a policy, exactly (no sampling).

    An episode starts from ``mdp.initial`` and ends on its first goal state, which counts as
    one step: ``steps_to_goal = steps_offtrack + steps_ontrack + 1`` and
    ``steps_zero + steps_low + steps_high = steps_ontrack`` (SPEC §7.3). The state distribution
    is propagated with the goal mass removed, for at most ``max_steps`` steps; an episode that
    has not arrived by then is counted as ``max_steps`` long (``reach_probability`` says how
    many arrive).

    Args:
        mdp: A racetrack MDP (features in :data:`FEATURE_NAMES` order).
        policy: ``(S,)`` deterministic or ``(S, A)`` stochastic.
        max_steps: Episode cap.

    Returns:
        ``{name: expected count}`` for :data:`STATISTICS` plus ``reach_probability``.
    """
    transition = mdp.policy_matrix(policy).to(torch.float64)
    # one step is D ← (T^π)ᵀ D: transpose once (CSR stays CSR), not at every step
    forward = _sparse.transpose(transition) if transition.is_sparse else transition.t()
    features = mdp.features.to_dense().to(torch.float64) if mdp.features.is_sparse else mdp.features.to(torch.float64)
    goal = _goal_mask(mdp)
    distribution = mdp.initial.to(torch.float64).clone()
    counts = torch.zeros(features.shape[1], dtype=torch.float64)
    for _ in range(max_steps):
        counts += distribution @ features
        distribution = distribution.masked_fill(goal, 0.0)
        if float(distribution.sum()) < 1e-12:
            break
        distribution = forward @ distribution
    reached = float(counts[0])
    on = float(counts[2:].sum())
    return {"steps_to_goal": float(counts.sum()), "steps_offtrack": float(counts[1]),
            "steps_ontrack": on, "steps_zero": float(counts[2]), "steps_low": float(counts[3]),
            "steps_high": float(counts[4]), "reach_probability": reached}


def sample_episodes(mdp: TabularMDP, policy: torch.Tensor, count: int, generator: torch.Generator, *,
                    max_steps: int = 100) -> tuple[list[list[int]], list[list[int]]]:
    """Roll out ``count`` episodes of a deterministic policy from start to goal (or ``max_steps``).

    The goal state is included with the policy's action there, so an episode's length is its
    steps to goal. Returns ragged ``(states, actions)`` lists for :class:`~torch_mapirl.Demonstrations`.
    """
    S = mdp.num_states
    matrix = mdp.transition_matrix
    crow, col, val = matrix.crow_indices(), matrix.col_indices(), matrix.values()
    goal = _goal_mask(mdp)
    all_states, all_actions = [], []
    for _ in range(count):
        state = int(torch.multinomial(mdp.initial.to(torch.float64), 1, generator=generator))
        states, actions = [], []
        for _ in range(max_steps):
            action = int(policy[state])
            states.append(state), actions.append(action)
            if bool(goal[state]):
                break
            row = action * S + state
            lo, hi = int(crow[row]), int(crow[row + 1])
            pick = int(torch.multinomial(val[lo:hi].to(torch.float64), 1, generator=generator))
            state = int(col[lo + pick])
        all_states.append(states), all_actions.append(actions)
    return all_states, all_actions
