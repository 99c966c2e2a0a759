r"""Bellman sweeps that bring a policy-iteration warm start closer to the optimum.

On a large MDP a cache miss of [`OptimalQ`][torch_mapirl.OptimalQ] starts policy iteration from the
greedy step of the nearest cached region, and every further iteration factors ``I − γT^π``
anew. One Bellman optimality sweep costs a sparse mat-vec, two orders of magnitude less than a
factorization at 10⁵ states, and sweeps from a policy's own values rise monotonically toward
``V*`` (``T V^π ≥ V^π``), so their greedy policy improves with every sweep. A few hundred of them
before policy iteration removes most of its iterations there (measured: 15 → 4 on a 20% step of
the 316 × 316 gridworld's weights; 1642 → 532 factorizations over a whole fit on 100 × 100).

Nothing here is final: policy iteration runs afterwards from the swept policy, with exact
evaluations, and stops only where its own improvement step changes nothing, so ``Q*`` is
exactly what policy iteration certifies. Only at actions that tie within the tie threshold
can the final policy differ from the one a plain warm start reaches.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.mdp import CheckedReward, TabularMDP, greedy_policy, q_of_checked

__all__ = ["presweep_policy", "PRESWEEP_CHUNK"]

#: Sweeps between two greedy checks; the sweeps stop when a chunk leaves the greedy policy unchanged.
PRESWEEP_CHUNK = 25


def presweep_policy(
    mdp: TabularMDP, reward: CheckedReward, values: Tensor, policy: Tensor, max_sweeps: int
) -> tuple[Tensor, int]:
    """The greedy policy after up to ``max_sweeps`` Bellman sweeps from ``values``.

    Args:
        mdp: The MDP.
        reward: The (centred) reward, unbatched.
        values: ``(S,)`` values ``V ≤ V*`` with ``V ≤ T V`` under ``reward``, so that the sweeps
            rise: a policy's values ``V^π``, or the constant ``min(min R, 0)/(1 − γ)``.
        policy: ``(S,)`` the current warm start; ties keep its actions.
        max_sweeps: Most sweeps, in chunks of `PRESWEEP_CHUNK`.

    Returns:
        ``(policy, sweeps)``: the improved warm start and the number of sweeps made.
    """
    S, A, gamma = mdp.num_states, mdp.num_actions, mdp.discount
    matrix = mdp.transition_matrix  # action-major (A·S, S): T V reshapes to (A, S) with no copy
    # (S,) for a state reward, else (A, S) in the layout of T V
    reward_rows = reward.tensor if reward.state_only else reward.tensor.t().contiguous()
    sweeps = 0
    while sweeps < max_sweeps:
        for _ in range(min(PRESWEEP_CHUNK, max_sweeps - sweeps)):
            backed_up = (matrix @ values).view(A, S)
            if reward.state_only:  # max_a [r(s) + γ(TV)(s, a)] = r(s) + γ max_a (TV)(s, a)
                values = reward_rows + gamma * backed_up.amax(0)
            else:
                values = (reward_rows + gamma * backed_up).amax(0)
            sweeps += 1
        improved = greedy_policy(q_of_checked(mdp, reward, values), current=policy)
        if torch.equal(improved, policy):
            break
        policy = improved
    return policy, sweeps
