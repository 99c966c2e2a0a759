r"""Racetrack episodes under a policy: the exact expected counts of Table 4, and sampled rollouts.

The racetrack's features mark goal, off-track and the three on-track speeds (in that order),
so an episode's statistics are feature counts along its trajectory until the first goal state.
"""

from __future__ import annotations

import torch

from torch_mapirl.mdp import TabularMDP, csr

__all__ = ["STATISTICS", "episode_statistics", "sample_episodes"]

STATISTICS = ("steps_to_goal", "steps_offtrack", "steps_ontrack", "steps_zero", "steps_low", "steps_high")


def _goal_mask(mdp: TabularMDP) -> torch.Tensor:
    return mdp.features[:, 0] > 0


def episode_statistics(mdp: TabularMDP, policy: torch.Tensor, *, max_steps: int = 500) -> dict[str, float]:
    r"""Expected per-episode counts of Table 4 for a policy, exactly (no sampling).

    An episode starts from ``mdp.initial`` and ends on its first goal state, which counts as
    one step: ``steps_to_goal = steps_offtrack + steps_ontrack + 1`` and
    ``steps_zero + steps_low + steps_high = steps_ontrack`` (Table 4). The state distribution
    is propagated with the goal mass removed, for at most ``max_steps`` steps; an episode that
    has not arrived by then is counted as ``max_steps`` long (``reach_probability`` says how
    many arrive).

    Args:
        mdp: A racetrack MDP (features in `FEATURE_NAMES` order).
        policy: ``(S,)`` deterministic or ``(S, A)`` stochastic.
        max_steps: Episode cap.

    Returns:
        ``{name: expected count}`` for `STATISTICS` plus ``reach_probability``.
    """
    transition = mdp.policy_matrix(policy).to(torch.float64)
    # one step is D ← (T^π)ᵀ D: transpose once (CSR stays CSR), not at every step
    forward = csr.transpose(transition) if transition.is_sparse else transition.t()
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
    return {
        "steps_to_goal": float(counts.sum()),
        "steps_offtrack": float(counts[1]),
        "steps_ontrack": on,
        "steps_zero": float(counts[2]),
        "steps_low": float(counts[3]),
        "steps_high": float(counts[4]),
        "reach_probability": reached,
    }


def sample_episodes(
    mdp: TabularMDP, policy: torch.Tensor, count: int, generator: torch.Generator, *, max_steps: int = 100
) -> tuple[list[list[int]], list[list[int]]]:
    """Roll out ``count`` episodes of a deterministic policy from start to goal (or ``max_steps``).

    The goal state is included with the policy's action there, so an episode's length is its
    steps to goal. Returns ragged ``(states, actions)`` lists for [`Demonstrations`][torch_mapirl.Demonstrations].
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
