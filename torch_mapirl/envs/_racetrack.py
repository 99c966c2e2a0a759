r"""The car-race domain of Tables 3–4 (modified from Boularias & Chaib-draa 2010).

The setting is in docs/math.md, The racetrack of Tables 3 and 4.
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
(``goal="reset"``, the default) or are absorbing (``goal="absorbing"``).

Features (state-only): goal location; off-track location; on-track (non-goal) with zero, low or
high net velocity, in that order. γ = 0.99; episodes start on an ``S`` cell at velocity 0.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from torch_mapirl._pictures import GridPictures
from torch_mapirl._reading import read_text_file
from torch_mapirl.envs import _render as render
from torch_mapirl.envs._base import TabularEnv
from torch_mapirl.envs._racetrack_episodes import STATISTICS, episode_statistics, sample_episodes
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP, csr

__all__ = [
    "racetrack_mdp",
    "racetrack_pictures",
    "RaceTrack",
    "RaceTrackEnv",
    "load_track",
    "episode_statistics",
    "sample_episodes",
    "render_track",
    "ACTION_NAMES",
    "FEATURE_NAMES",
    "STATISTICS",
    "SLOW_EXPERT",
    "FAST_EXPERT",
    "DEFAULT_MAP",
]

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
        """Number of locations ``L``."""
        return len(self.cells)


def load_track(source: str | os.PathLike | None = None) -> RaceTrack:
    """Parse a map file (or, when ``source`` contains a newline, map text).

    Lines starting with ``;`` are comments. All rows must have equal length.

    Raises:
        FileNotFoundError: ``source`` names no file.
        FileFormatError: The file is not UTF-8 text.
        ArgumentError: Unknown characters, ragged rows, or no start or goal cell.
    """
    if source is None:
        source = DEFAULT_MAP
    if isinstance(source, str) and "\n" in source:
        text = source
    else:
        text = read_text_file(source, "racetrack map")
    lines = [line.rstrip("\n") for line in text.splitlines() if line.strip() and not line.startswith(";")]
    if not lines:
        raise ArgumentError("the racetrack map has no rows")
    width = len(lines[0])
    for number, line in enumerate(lines):
        if len(line) != width:
            raise ArgumentError(f"racetrack map row {number} has {len(line)} cells, expected {width}")
        bad = sorted(set(line) - set(CELL_KINDS) - {"x"})
        if bad:
            raise ArgumentError(
                f"racetrack map row {number} has unknown cell {bad[0]!r}; allowed: '.', 'S', 'G', '#', 'x'"
            )
    grid = np.array([list(line) for line in lines])
    index = -np.ones(grid.shape, dtype=np.int64)
    located = np.argwhere(grid != "x")
    index[located[:, 0], located[:, 1]] = np.arange(len(located))
    kinds = grid[located[:, 0], located[:, 1]]
    for needed, name in (("S", "start"), ("G", "goal")):
        if not (kinds == needed).any():
            raise ArgumentError(f"the racetrack map has no {name} cell {needed!r}")
    return RaceTrack(len(lines), width, located, kinds, index)


def racetrack_pictures(track: RaceTrack | None = None, *, cell: int = 12) -> GridPictures:
    """Pictures of rewards on the track's cells, each averaged over the nine velocities.

    Actions are accelerations, not moves on the grid, so there is no policy picture.

    Args:
        track: The track (the default map when omitted).
        cell: Pixels per grid cell.

    Returns:
        A `GridPictures`.
    """
    track = load_track() if track is None else track
    flat = track.cells[:, 0] * track.cols + track.cells[:, 1]
    return GridPictures(track.rows, track.cols, np.repeat(flat, VELOCITIES * VELOCITIES), None, cell)


def _net(vx: int, vy: int) -> int:
    return vx * vx + vy * vy


def _check_options(goal: str, low_success: float, high_success: float) -> None:
    """Validate the goal handling and the two control success probabilities.

    Raises:
        ArgumentError: ``goal`` is unknown or a probability lies outside [0, 1].
    """
    if goal not in ("absorbing", "reset"):
        raise ArgumentError(f"goal must be 'absorbing' or 'reset'; got {goal!r}")
    for name, p in (("low_success", low_success), ("high_success", high_success)):
        if isinstance(p, bool) or not 0.0 <= float(p) <= 1.0:
            raise ArgumentError(f"{name} must lie in [0, 1]; got {p!r}")


def _goal_outcomes(s: int, initial: np.ndarray, goal: str) -> list[tuple[int, float]]:
    """``(next state, probability)`` pairs from goal state ``s`` (any action)."""
    if goal == "absorbing":
        return [(s, 1.0)]
    return [(int(start), float(initial[start])) for start in np.flatnonzero(initial)]


def _control_outcomes(
    track: RaceTrack, loc: int, velocity: tuple[int, int], delta: tuple[int, int], p: float
) -> dict[int, float]:
    """``{next state: probability}`` of one control from a non-goal state.

    Args:
        track: The track.
        loc: Current location.
        velocity: Current ``(v_x, v_y)``.
        delta: The action's ``(Δv_x, Δv_y)``.
        p: Probability that the control succeeds.
    """
    V = VELOCITIES
    vx, vy = velocity
    r, c = track.cells[loc]
    tried = (min(max(vx + delta[0], 0), V - 1), min(max(vy + delta[1], 0), V - 1))
    outcomes = {}
    for (nvx, nvy), q in ((tried, p), ((vx, vy), 1.0 - p)):
        if q == 0:
            continue
        nr, nc = r + nvy, c + nvx
        inside = 0 <= nr < track.rows and 0 <= nc < track.cols and track.index[nr, nc] >= 0
        target = track.index[nr, nc] * V * V + nvx * V + nvy if inside else loc * V * V
        outcomes[int(target)] = outcomes.get(int(target), 0.0) + q
    return outcomes


def _transition_entries(
    track: RaceTrack, initial: np.ndarray, goal: str, low_success: float, high_success: float
) -> tuple[list[int], list[int], list[float]]:
    """COO entries ``(rows, cols, vals)`` of the ``(A·S, S)`` transition matrix (row ``a·S + s``)."""
    V = VELOCITIES
    S = track.num_locations * V * V
    rows, cols, vals = [], [], []
    for loc in range(track.num_locations):
        for vx in range(V):
            for vy in range(V):
                s = loc * V * V + vx * V + vy
                p = float(high_success if _net(vx, vy) > 2 else low_success)
                for a, delta in enumerate(ACTION_DELTAS):
                    if track.kinds[loc] == "G":
                        outcomes = _goal_outcomes(s, initial, goal)
                    else:
                        outcomes = _control_outcomes(track, loc, (vx, vy), delta, p).items()
                    for target, q in outcomes:
                        rows.append(a * S + s), cols.append(target), vals.append(q)
    return rows, cols, vals


def _state_features(track: RaceTrack) -> torch.Tensor:
    """The ``(S, 5)`` one-hot state features in `FEATURE_NAMES` order."""
    V = VELOCITIES
    features = torch.zeros(track.num_locations * V * V, len(FEATURE_NAMES), dtype=torch.float64)
    for loc in range(track.num_locations):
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
    return features


def racetrack_mdp(
    track: RaceTrack | str | os.PathLike | None = None,
    *,
    goal: str = "reset",
    low_success: float = 0.9,
    high_success: float = 0.6,
    discount: float = 0.99,
    dtype: torch.dtype = torch.float64,
) -> TabularMDP:
    """Build the racetrack as a sparse [`TabularMDP`][] with the 5 features.

    Args:
        track: A `RaceTrack`, a map path or map text; the default map when omitted.
        goal: ``"reset"`` (default: a goal state returns to the start distribution,
            the option under which the default map matches Table 4's fast expert) or
            ``"absorbing"``.
        low_success: Control success at zero or low net velocity.
        high_success: Control success at high net velocity.
        discount: γ.
        dtype: float32 or float64.

    Returns:
        The MDP; ``initial`` is uniform over start cells at velocity 0.
    """
    if not isinstance(track, RaceTrack):
        track = load_track(track)
    _check_options(goal, low_success, high_success)
    L, V, A = track.num_locations, VELOCITIES, len(ACTION_DELTAS)
    S = L * V * V
    initial = np.zeros(S)
    starts = np.flatnonzero(track.kinds == "S")
    initial[starts * V * V] = 1.0 / len(starts)
    rows, cols, vals = _transition_entries(track, initial, goal, low_success, high_success)
    matrix = csr.csr_from_coo(
        torch.tensor(rows), torch.tensor(cols), torch.tensor(vals, dtype=torch.float64), (A * S, S)
    )
    features = _state_features(track)
    return TabularMDP(matrix, discount, torch.tensor(initial), features).to(dtype=dtype)


class RaceTrackEnv(TabularEnv):
    """Gymnasium view of [`racetrack_mdp`][] (id ``torch_mapirl/RaceTrack-v0``).

    Episodes terminate on reaching a goal cell (the statistics of Table 4 run start to goal).

    Args:
        weights (Tensor | None): ``(5,)`` feature weights of the reward (default: the fast expert's).
        track (str | os.PathLike | None): Map path or text (default map when omitted).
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
            image[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell] = color
    image[::cell, :] = render.GRID_LINE
    image[:, ::cell] = render.GRID_LINE
    inset = max(1, cell // 3)
    for r, c in path[:-1]:
        image[r * cell + inset : (r + 1) * cell - inset, c * cell + inset : (c + 1) * cell - inset] = (200, 60, 60)
    if path:
        render.draw_agent(image, path[-1][0] * cell, path[-1][1] * cell, cell)
    return np.ascontiguousarray(image)
