"""A gymnasium Env whose dynamics are exactly a [`TabularMDP`][torch_mapirl.TabularMDP].

The transition model is exposed FrozenLake-style as ``P[s][a] = [(prob, next_state, reward,
terminated), ...]`` built from the MDP's own transition matrix, and ``step`` samples from that
list, so the env and the tabular model cannot drift apart. Episodes never terminate (the
paper's domains are continuing tasks); registration adds a time limit.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.envs.toy_text.utils import categorical_sample

from torch_mapirl.envs import _render as render
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP

__all__ = ["TabularEnv"]


class TabularEnv(gym.Env):
    """Discrete env backed by a tabular MDP and a reward.

    Args:
        mdp: The exact model; its initial distribution is the reset distribution.
        reward (Tensor | None): ``(S,)`` state reward or ``(S, A)`` state-action reward, received for the
            state-action pair the step starts from.
        render_mode: ``None``, ``"ansi"`` or ``"rgb_array"``.

    Attributes:
        mdp: The tabular model (float64, CPU).
        reward: ``(S, A)`` numpy array of rewards.
        P: FrozenLake-style transition lists.
        initial_state_distrib: ``(S,)`` numpy reset distribution.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, mdp: TabularMDP, reward, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ArgumentError(
                f"render_mode must be one of {self.metadata['render_modes']} or None; got {render_mode!r}"
            )
        self.mdp = mdp.to(device="cpu", dtype=torch.float64)
        S, A = self.mdp.num_states, self.mdp.num_actions
        reward = torch.as_tensor(reward, dtype=torch.float64)
        if tuple(reward.shape) == (S,):
            reward = reward[:, None].expand(S, A)
        if tuple(reward.shape) != (S, A):
            raise ArgumentError(f"reward must have shape ({S},) or ({S}, {A}); got {tuple(reward.shape)}")
        if not bool(torch.isfinite(reward).all()):
            bad = tuple(int(i) for i in (~torch.isfinite(reward)).nonzero()[0])
            raise ArgumentError(f"reward{list(bad)} = {reward[bad].item()} is not finite: an episode would return it")
        self.reward = reward.numpy().copy()
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(S)
        self.action_space = spaces.Discrete(A)
        self.initial_state_distrib = self.mdp.initial.numpy().copy()
        self.P = _transition_lists(self.mdp, self.reward)
        self.s = 0
        self.lastaction: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset to a state drawn from ``initial_state_distrib``.

        Args:
            seed: Seed of ``np_random``.
            options: Unused.

        Returns:
            (tuple[int, dict]): ``(state, {"prob": p})`` with ``p`` the start probability of ``state``.
        """
        super().reset(seed=seed)
        self.s = int(categorical_sample(self.initial_state_distrib, self.np_random))
        self.lastaction = None
        return self.s, {"prob": float(self.initial_state_distrib[self.s])}

    def step(self, action):
        """Take ``action`` from the current state, sampling the next one from ``P``.

        Returns:
            (tuple[int, float, bool, bool, dict]): ``(next_state, reward, terminated, False, {"prob": p})``
                with ``p`` the probability of the sampled transition.
        """
        transitions = self.P[self.s][int(action)]
        index = categorical_sample([t[0] for t in transitions], self.np_random)
        prob, next_state, reward, terminated = transitions[index]
        self.s, self.lastaction = next_state, int(action)
        return next_state, reward, terminated, False, {"prob": prob}

    def render(self):
        """The frame of ``render_mode``: a string (``"ansi"``), an RGB array (``"rgb_array"``) or ``None``."""
        if self.render_mode == "ansi":
            return self._render_ansi()
        if self.render_mode == "rgb_array":
            return self._render_rgb()
        return None

    def _render_ansi(self) -> str:
        """States in a row, the current one in brackets, then the last action."""
        cells = " ".join(f"[s{i}]" if i == self.s else f" s{i} " for i in range(self.mdp.num_states))
        last = "" if self.lastaction is None else f"  (last action {self.lastaction})"
        return cells + last + "\n"

    def _render_rgb(self) -> np.ndarray:
        """States as a row of cells shaded by mean reward, the agent as a dark square."""
        S = self.mdp.num_states
        cell = max(4, min(48, 960 // S))
        colors = render.reward_colors(self.reward.mean(1))
        image = np.repeat(np.repeat(colors[None, :, :], cell, axis=0), cell, axis=1)
        image[:, ::cell] = render.GRID_LINE
        render.draw_agent(image, 0, self.s * cell, cell)
        return np.ascontiguousarray(image)


def _transition_lists(mdp: TabularMDP, reward: np.ndarray) -> dict[int, dict[int, list]]:
    """``P[s][a]`` from the action-major transition matrix, skipping zero entries."""
    S, A = mdp.num_states, mdp.num_actions
    matrix = mdp.transition_matrix
    if mdp.is_sparse:
        crow = matrix.crow_indices().numpy()
        col = matrix.col_indices().numpy()
        val = matrix.values().numpy()
        rows = [(col[crow[r] : crow[r + 1]], val[crow[r] : crow[r + 1]]) for r in range(A * S)]
    else:
        dense = matrix.numpy()
        rows = []
        for r in range(A * S):
            nz = np.flatnonzero(dense[r])
            rows.append((nz, dense[r, nz]))
    table: dict[int, dict[int, list]] = {}
    for s in range(S):
        table[s] = {}
        for a in range(A):
            cols, vals = rows[a * S + s]
            r = float(reward[s, a])
            table[s][a] = [(float(p), int(c), r, False) for c, p in zip(cols, vals, strict=False) if p > 0]
    return table
