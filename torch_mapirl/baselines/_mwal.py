r"""MWAL: multiplicative weights for apprenticeship learning (Syed & Schapire 2008; docs/math.md, MWAL).

The game value ``f_G`` of Table 1 has a zero gradient almost everywhere (docs/math.md, MWAL game value f_G), so it is
optimized here by MWAL's own algorithm: weights on the simplex over the features ``(φ, −φ)``
(signed rewards), ``ψ_t = π*(Φ' w_t)``, and the multiplicative update
``W_i ← W_i · β_mw^{G_i}`` with ``G_i = ((1−γ)(μ_i^{(t)} − μ̂_{E,i}) + 2)/4``,
``β_mw = (1 + √(2 ln k / T))^{-1}``. The output is the uniform mixture of ``ψ_1..ψ_T``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl.data import Demonstrations
from torch_mapirl.errors import ArgumentError
from torch_mapirl.likelihoods import horizon_steps
from torch_mapirl.mdp import TabularMDP, policy_iteration, state_action_occupancy

__all__ = ["mwal", "MWALResult"]


@dataclass
class MWALResult:
    """An MWAL run.

    Attributes:
        policies: ``(T, S)`` the policies ψ_t whose uniform mixture is the output.
        weights: ``(T, 2K)`` the simplex weights w_t over ``(φ, −φ)``.
        occupancy: ``(S, A)`` state-action occupancy of the mixture.
        feature_expectations: ``(K,)`` the mixture's ``Φᵀρ``.
        game_value: ``min_i`` over the signed features of (mixture − expert) feature expectations.
        runtime: Seconds.
    """

    policies: Tensor
    weights: Tensor
    occupancy: Tensor
    feature_expectations: Tensor
    game_value: float
    runtime: float = 0.0
    history: list[float] = field(default_factory=list)

    def value(self, mdp: TabularMDP, reward: Tensor) -> float:
        """The mixture's infinite-horizon value ``αᵀV`` on ``reward``: the mean over its policies."""
        from torch_mapirl.mdp import policy_evaluation

        values = policy_evaluation(mdp, reward, self.policies)
        return float((values @ mdp.initial).mean())


def mwal(
    mdp: TabularMDP, demonstrations: Demonstrations, *, iterations: int = 100, horizon: str | int = "match_data"
) -> MWALResult:
    """Run MWAL for ``iterations`` rounds (one MDP solve each, warm-started).

    Args:
        mdp: The MDP; its state features must lie in [−1, 1].
        demonstrations: Expert data.
        iterations: T.
        horizon: Horizon of the policies' feature expectations μ^{(t)}. ``"match_data"`` (default)
            uses the longest demonstration, like μ̂_E: with 50-step data at γ = 0.99 the
            infinite-horizon μ of partition features sums to 100 against μ̂_E's 39.5, and no
            mixture can match it. ``"infinite"`` follows Syed & Schapire literally.

    Returns:
        An [`MWALResult`][].
    """
    if mdp.features is None or mdp.feature_kind != "state":
        raise ArgumentError("mwal needs an MDP with state features")
    check_int(iterations, "iterations")
    steps = horizon_steps(demonstrations, horizon)
    start_time = time.perf_counter()
    demonstrations.check_mdp(mdp)
    expert = demonstrations.feature_expectations(mdp)
    signed_expert = torch.cat([expert, -expert])
    k = signed_expert.numel()
    beta = 1.0 / (1.0 + math.sqrt(2.0 * math.log(k) / iterations))
    log_weights = torch.zeros(k, dtype=mdp.dtype)
    policies, weights, occupancies, history = [], [], [], []
    policy = None
    for _ in range(iterations):
        w = torch.softmax(log_weights, 0)  # W / ΣW, computed in log space
        signed = w[: k // 2] - w[k // 2 :]  # reward weight of (φ, −φ)
        solution = policy_iteration(mdp, mdp.linear_reward(signed), initial_policy=policy)
        policy = solution.policy
        if steps is None:
            occupancy = state_action_occupancy(mdp, policy, factorization=solution.factorization)
        else:
            occupancy = state_action_occupancy(mdp, policy, horizon=steps)
        mu = mdp.feature_expectations(occupancy)
        gap = torch.cat([mu, -mu]) - signed_expert
        gain = ((1 - mdp.discount) * gap + 2) / 4
        log_weights = log_weights + math.log(beta) * gain
        policies.append(policy)
        weights.append(w)
        occupancies.append(occupancy)
        history.append(float(gap.min()))
    occupancy = torch.stack(occupancies).mean(0)
    features = mdp.feature_expectations(occupancy)
    game = float((torch.cat([features, -features]) - signed_expert).min())
    return MWALResult(
        torch.stack(policies),
        torch.stack(weights),
        occupancy,
        features,
        game,
        time.perf_counter() - start_time,
        history,
    )
