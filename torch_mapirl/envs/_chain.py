r"""The 5-state chain of Figure 1 (docs/math.md, The five-state chain of Figure 1).

States s1..s5 left to right, two actions, γ = 0.9. ``a1`` moves right with probability 0.6
and left with 0.4 (a left move at s1 and a right move at s5 stay put); ``a2`` jumps to s1.
The true reward is ``r = [0.1, 0, 0, 0, 1]``, whose optimal policy is a1 everywhere with
``Q*(s1, ·) = (2.144, 2.030)``.
"""

from __future__ import annotations

import torch

from torch_mapirl.envs._base import TabularEnv
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP

__all__ = ["chain_mdp", "ChainEnv", "CHAIN_TRUE_REWARD", "CHAIN_FEATURE_MODES"]

#: The true state reward of the chain experiment.
CHAIN_TRUE_REWARD = (0.1, 0.0, 0.0, 0.0, 1.0)

CHAIN_FEATURE_MODES = ("endpoints", "states")


def chain_mdp(
    discount: float = 0.9,
    *,
    features: str = "endpoints",
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> TabularMDP:
    """The Figure 1 chain as a [`TabularMDP`][] with a uniform initial distribution.

    Args:
        discount: γ (0.9 in the paper).
        features: ``"endpoints"`` gives two state features, the indicators of s1 and s5, so
            that a linear reward's weight is exactly ``(r1, r5)`` with ``r2..r4 = 0`` known, as
            in Figure 1; ``"states"`` gives the 5 one-hot state indicators.
        dtype: float32 or float64.
        device: Torch device.

    Returns:
        The chain MDP (dense; it has 5 states).
    """
    if features not in CHAIN_FEATURE_MODES:
        raise ArgumentError(f"features must be one of {CHAIN_FEATURE_MODES}; got {features!r}")
    S = 5
    transitions = torch.zeros(S, 2, S, dtype=torch.float64)
    for s in range(S):
        transitions[s, 0, min(s + 1, S - 1)] += 0.6
        transitions[s, 0, max(s - 1, 0)] += 0.4
        transitions[s, 1, 0] = 1.0
    eye = torch.eye(S, dtype=torch.float64)
    phi = eye[:, [0, S - 1]] if features == "endpoints" else eye
    return TabularMDP(transitions, discount, None, phi).to(device=device, dtype=dtype)


class ChainEnv(TabularEnv):
    """Gymnasium view of [`chain_mdp`][] (id ``torch_mapirl/Chain-v0``).

    Args:
        reward (Tensor | None): ``(5,)`` state reward; the true reward of the experiment by default.
        discount: γ of the underlying model.
        render_mode: ``None``, ``"ansi"`` or ``"rgb_array"``.
    """

    def __init__(self, reward=CHAIN_TRUE_REWARD, discount: float = 0.9, render_mode: str | None = None) -> None:
        super().__init__(chain_mdp(discount), torch.as_tensor(reward, dtype=torch.float64), render_mode)
