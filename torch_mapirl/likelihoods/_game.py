r"""f_G: the MWAL game value (Syed & Schapire 2008; docs/math.md, MWAL game value f_G).

``f_G(R) = min_i [V_i^{π*(R)} − V̂_i^E]`` with ``V_i^π = (Φᵀρ^π)_i``. It depends on ``R`` only
through ``π*(R)``, so it is **piecewise constant and its gradient is zero almost everywhere**:
it can be evaluated and compared inside the MAP framework, but gradient ascent cannot optimize
it (use [`torch_mapirl.baselines`][] MWAL for that). The returned tensor is connected to the
reward with an exactly zero gradient so that it composes with other terms.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.likelihoods._base import Likelihood
from torch_mapirl.mdp import check_reward, state_action_occupancy, without_offset

__all__ = ["GameLikelihood"]


class GameLikelihood(Likelihood):
    """The MWAL game value as a likelihood ``exp(β f_G)``; zero gradient almost everywhere.

    Args:
        mdp (TabularMDP): The MDP; must have features.
        demonstrations (Demonstrations): Expert data.
        beta: β.
        **kwargs (object): ``optimal_q``, ``cache_size``, ``cache_mode``.
    """

    #: f(cR) = c·f(R) for c > 0 (or f(cR) = f(R)): without a prior no maximizer is unique.
    identified_without_prior = False

    def __init__(self, mdp, demonstrations, *, beta: float = 1.0, **kwargs) -> None:
        if mdp.features is None:
            raise ArgumentError("GameLikelihood needs an MDP with features")
        super().__init__(mdp, demonstrations, beta=beta, **kwargs)
        self.register_buffer("feature_expectations", demonstrations.feature_expectations(mdp))

    def game_value(self, reward: Tensor) -> Tensor:
        """``f_G(R)`` for one reward or a batch, without gradient."""
        # shift-invariant (a function of the optimal policy): solve without the offset
        checked = check_reward(self.mdp, without_offset(self.mdp, reward.detach()))
        values = []
        with torch.no_grad():
            for r in checked.flat():
                region = self.optimal_q.region(r)  # reuse its factorization for the occupancy
                occupancy = state_action_occupancy(self.mdp, region.policy, factorization=region.factorization)
                gap = self.mdp.feature_expectations(occupancy) - self.feature_expectations
                values.append(gap.min())
        return torch.stack(values).reshape(checked.batch)

    def forward(self, reward: Tensor) -> Tensor:
        """``β f_G(R)``, attached to ``reward`` with an exactly zero gradient.

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(...)`` in ``reward``'s dtype: one value per reward (0-dim for a single reward).
        """
        value = self._scaled(self.game_value(reward))
        state_only = check_reward(self.mdp, reward).state_only
        anchor = reward.sum(dim=-1) if state_only else reward.sum(dim=(-2, -1))
        return value.to(reward.dtype) + 0.0 * anchor

    def _scaled(self, game_value: Tensor) -> Tensor:
        """``β f_G`` (with the data's scale) of a game value."""
        return self.data_scale * self.beta * game_value

    def value_and_gradient(
        self, reward: Tensor, *, gradient: bool = True, check: bool = True
    ) -> tuple[Tensor, Tensor | None]:
        """``β f_G(R)`` and its gradient, exactly zero: the game value is piecewise constant in ``R``.

        See [`Likelihood.value_and_gradient`][torch_mapirl.likelihoods.Likelihood.value_and_gradient] for the arguments.
        """
        reward, _ = self.one_reward(reward, check)
        value = self._scaled(self.game_value(reward)).to(reward.dtype)
        return value, torch.zeros_like(reward) if gradient else None
