r"""f_V: Ng & Russell's value gap from trajectories, and MMP (docs/math.md, Value gap f_V and MMP).

``f_V(R) = V̂^E(R) − V*(α; R) = Σ ρ̂_E R − αᵀV*(R)`` is concave and normally ≤ 0 (the
empirical value is a truncated, hence low, estimate). The likelihood term is
``β·(−ξ^q)`` with the MMP slack ``ξ = max(0, −f_V)``, q ∈ {1, 2}: MMP without the loss function
is MAP with this likelihood and a Gaussian prior with σ² = 1/λ. Unlike the authors'
``calLogLLH_MMP.m`` it holds no prior term (that belongs to the prior) and q = 2 keeps its
factor 2 in the gradient.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.likelihoods._base import Likelihood, mass_difference
from torch_mapirl.mdp import check_reward, split_offset

__all__ = ["ValueLikelihood"]


class ValueLikelihood(Likelihood):
    """The (MMP) value-gap likelihood ``exp(−β ξ^q)``.

    Args:
        mdp (TabularMDP): The MDP (its ``initial`` is α).
        demonstrations (Demonstrations): Expert data (discounted with the MDP's γ).
        beta: β.
        power: Slack power q ∈ {1, 2}.
        **kwargs (object): ``optimal_q``, ``cache_size``, ``cache_mode``.
    """

    #: f(cR) = c·f(R) for c > 0 (or f(cR) = f(R)): without a prior no maximizer is unique.
    identified_without_prior = False

    def __init__(self, mdp, demonstrations, *, beta: float = 1.0, power: int = 1, **kwargs) -> None:
        super().__init__(mdp, demonstrations, beta=beta, **kwargs)
        if power not in (1, 2) or isinstance(power, bool):
            raise ArgumentError(f"power must be 1 or 2; got {power!r}")
        self.power = power
        self.register_buffer("occupancy", demonstrations.occupancy(mdp))

    def value_gap(self, reward: Tensor) -> Tensor:
        """``f_V(R) = Σ ρ̂_E R − αᵀV*(R)``."""
        state_only = check_reward(self.mdp, reward).state_only
        # f_V(r + c) = f_V(r) + c·(Σρ̂_E − 1/(1−γ)): solve the centred reward, add the offset's share
        centred, offset = split_offset(self.mdp, reward)
        _, values = self.optimal_q(centred, return_values=True)
        return self._gap(centred, offset, values, state_only)

    def _gap(self, centred: Tensor, offset: Tensor, values: Tensor, state_only: bool) -> Tensor:
        """``f_V`` from the centred reward, its offset and ``V*`` of the centred reward (the formula, once)."""
        occupancy = self._occupancy(state_only)
        empirical = (occupancy * centred).sum(dim=-1 if state_only else (-2, -1))
        return empirical - values @ self.mdp.initial + offset * self.offset_slope()

    def _occupancy(self, state_only: bool) -> Tensor:
        """``ρ̂_E`` as the reward is laid out: per state for a state reward, per state-action otherwise."""
        return self.occupancy.sum(-1) if state_only else self.occupancy

    def _of_gap(self, gap: Tensor) -> Tensor:
        """``−β ξ^q`` with ``ξ = max(0, −f_V)``."""
        return -self.data_scale * self.beta * torch.clamp(-gap, min=0.0) ** self.power

    def offset_slope(self) -> float:
        """``k`` with ``f_V(R + c) = f_V(R) + k·c``: the data's discounted mass minus ``1/(1 − γ)``.

        Negative for truncated demonstrations: a large negative offset makes the truncated
        empirical value exceed V*, so the slack vanishes. That is the likelihood's own
        mathematics (Ng & Russell's estimate), not rounding.
        """
        return mass_difference(float(self.occupancy.sum()), 1.0 / (1.0 - self.mdp.discount))

    def forward(self, reward: Tensor) -> Tensor:
        """``−β ξ^q`` with the slack ``ξ = max(0, −f_V(R))``.

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(...)``: one value per reward (0-dim for a single reward).
        """
        return self._of_gap(self.value_gap(reward))

    def value_and_gradient(
        self, reward: Tensor, *, gradient: bool = True, check: bool = True
    ) -> tuple[Tensor, Tensor | None]:
        """``L`` and ``∂L/∂R``: ``∂f_V/∂R = ρ̂_E − Jᵀ(0, α)``, through the slack where it is active.

        See [`Likelihood.value_and_gradient`][torch_mapirl.likelihoods.Likelihood.value_and_gradient] for the arguments.
        """
        reward, state_only = self.one_reward(reward, check)
        centred, offset = split_offset(self.mdp, reward)
        solution = self.optimal_q.solve(centred, check=False)
        gap = self._gap(centred, offset, solution.values, state_only)
        value = self._of_gap(gap)
        if not gradient:
            return value, None
        # torch's clamp passes the gradient at the bound too, and dξ^q/dξ = q ξ^(q−1)
        slack = torch.clamp(-gap, min=0.0)
        scale = self.data_scale * self.beta
        d_gap = scale * self.power * slack ** (self.power - 1) if bool(gap <= 0) else slack.new_zeros(())
        S, A = self.mdp.num_states, self.mdp.num_actions
        through_values = solution.linearization().adjoint(reward.new_zeros(S, A), -d_gap * self.mdp.initial)
        return value, through_values + d_gap * self._occupancy(state_only)

    def extra_repr(self) -> str:
        """β, the number of trajectories and the slack power q."""
        return super().extra_repr() + f", power={self.power}"
