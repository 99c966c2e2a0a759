r"""Policy matching f_J (Neu & Szepesvári 2007; docs/math.md, Policy matching f_J).

``f_J(R) = −Σ_{s,a} μ̂_E(s) (J(s, a; R) − π̂_E(s, a))²`` with ``J = softmax_a(β_J Q*)``, and
``log P(X | R) = β f_J``. PlainPM is this likelihood under the uniform prior.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl._arguments import check_positive
from torch_mapirl.likelihoods._base import Likelihood, value_and_gradient_of_q
from torch_mapirl.mdp import without_offset

__all__ = ["PolicyMatchingLikelihood"]


class PolicyMatchingLikelihood(Likelihood):
    """Squared distance between the Boltzmann policy of ``Q*`` and the empirical policy.

    Args:
        mdp (TabularMDP): The MDP.
        demonstrations (Demonstrations): Expert data.
        beta: β multiplying f_J in ``exp(β f_J)``.
        policy_beta: β_J inside the softmax ``J = softmax(β_J Q*)`` (the authors' ``eta = 1``).
        **kwargs (object): ``optimal_q``, ``cache_size``, ``cache_mode``.
    """

    def __init__(self, mdp, demonstrations, *, beta: float = 1.0, policy_beta: float = 1.0, **kwargs) -> None:
        super().__init__(mdp, demonstrations, beta=beta, **kwargs)
        self.policy_beta = check_positive(policy_beta, "policy_beta")
        self.register_buffer("visitation", demonstrations.visitation(mdp))
        self.register_buffer("empirical_policy", demonstrations.empirical_policy(mdp))

    def data_count(self) -> int:
        """The demonstrated steps ``Σ_m H_m``: the visitation ``μ̂_E`` is normalized by them."""
        return self.demonstrations.total_steps

    def boltzmann_policy(self, reward: Tensor) -> Tensor:
        """``J(s, a; R) = softmax_a(β_J Q*(s, a))``."""
        q = self.optimal_q(without_offset(self.mdp, reward))  # shift-invariant: solve without it
        return self.policy_of(q)

    def policy_of(self, q: Tensor) -> Tensor:
        """``softmax_a(β_J Q)`` of given action values."""
        return torch.softmax(self.policy_beta * q, dim=-1)

    def matching(self, policy: Tensor) -> Tensor:
        """``−β Σ_{s,a} μ̂_E(s) (J − π̂_E)²`` of a given policy ``J`` ``(..., S, A)`` (the formula, once)."""
        gap = policy - self.empirical_policy
        return -(self._weights() * gap * gap).sum(dim=(-2, -1))

    def _weights(self) -> Tensor:
        """``β μ̂_E(s)`` per state, as a column ``(S, 1)`` (with the data's scale)."""
        return (self.data_scale * self.beta) * self.visitation[:, None]

    def forward(self, reward: Tensor) -> Tensor:
        """``β f_J(R) = −β Σ_{s,a} μ̂_E(s) (J(s, a; R) − π̂_E(s, a))²``.

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(...)``: one value per reward (0-dim for a single reward).
        """
        return self.matching(self.boltzmann_policy(reward))

    value_and_gradient = value_and_gradient_of_q  # the closed form, stated on this class

    def _of_q(self, q: Tensor, gradient: bool) -> tuple[Tensor, Tensor | None]:
        """``L`` and ``∂L/∂R = Jᵀ c``: ``c = β_J J ⊙ (g − (J·g)_s)`` with ``g = ∂L/∂J = −2βμ̂(J − π̂)``."""
        policy = self.policy_of(q)
        if not gradient:
            return self.matching(policy), None
        g = -2.0 * self._weights() * (policy - self.empirical_policy)
        return self.matching(policy), self.policy_beta * policy * (g - (policy * g).sum(-1, keepdim=True))

    def extra_repr(self) -> str:
        """β, the number of trajectories and β_J."""
        return super().extra_repr() + f", policy_beta={self.policy_beta}"
