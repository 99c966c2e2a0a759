"""The action-major column layout ``(S·A, b)`` in which whole Bellman sweeps are one product.

Row ``a·S + s`` of the MDP's transition matrix is ``P(· | s, a)``, so a batch of ``b`` rewards
laid out the same way lets one sparse matrix-matrix product back up every state, action and
reward at once.
"""

from __future__ import annotations

from torch import Tensor

from torch_mapirl.mdp.checks import CheckedReward
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = ["reward_columns"]


def reward_columns(mdp: TabularMDP, reward: CheckedReward) -> Tensor:
    """A reward batch as action-major columns.

    Args:
        mdp: The MDP.
        reward: A checked reward ``(*batch, S)`` or ``(*batch, S, A)``.

    Returns:
        ``(S·A, b)`` contiguous, row ``a·S + s`` holding ``R(s, a)`` of every batch element.
    """
    S, A = mdp.num_states, mdp.num_actions
    sa = reward.state_action(A).reshape(-1, S, A)
    return sa.permute(2, 1, 0).reshape(A * S, -1).contiguous()
