r"""The BIRL likelihood (Ramachandran & Amir 2007; Eq. 4; docs/math.md, Boltzmann likelihood f_B).

``log P(X | R) = Σ_{s,a} n(s, a) [β Q*(s, a) − log Σ_b exp(β Q*(s, b))]``

computed with a max-shifted log-softmax (stable for large ``β·Q``); the gradient flows through
the adjoint of [`OptimalQ`][torch_mapirl.OptimalQ], i.e. ``c(s, a) = β[n(s, a) − p_β(a|s) Σ_b n(s, b)]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.likelihoods._base import value_and_gradient_of_q
from torch_mapirl.likelihoods._choice import ChoiceLikelihood
from torch_mapirl.mdp import without_offset
from torch_mapirl.qstar import Linearization

__all__ = ["BoltzmannLikelihood", "BoltzmannCurvature"]


class BoltzmannLikelihood(ChoiceLikelihood):
    """BIRL's Boltzmann likelihood of the demonstrated state-action counts, ``Σ n(s, a) log softmax_a(βQ*)``.

    Args:
        mdp (TabularMDP): The MDP.
        demonstrations (Demonstrations): Expert data; every step counts (docs/math.md, Shapes and conventions).
        beta: Boltzmann inverse temperature β (the authors' ``eta``).
        **kwargs (object): ``optimal_q``, ``cache_size``, ``cache_mode``
            (see [`Likelihood`][torch_mapirl.Likelihood]).
    """

    def __init__(self, mdp, demonstrations, *, beta: float = 1.0, **kwargs) -> None:
        super().__init__(mdp, demonstrations, beta=beta, **kwargs)

    def log_choice_probabilities(self, reward: Tensor) -> Tensor:
        """``log p_β(a|s) = log softmax_a(β Q*(s, a))``: ``(..., S, A)``, differentiable.

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(..., S, A)`` log choice probabilities (what robust standard errors score).
        """
        q = self.optimal_q(without_offset(self.mdp, reward))  # shift-invariant: solve without it
        return self.log_policy(q)

    def log_policy(self, q: Tensor) -> Tensor:
        """``log softmax_a(β Q)`` of given action values (max-shifted: stable for large ``β·Q``)."""
        return torch.log_softmax(self.beta * q, dim=-1)

    value_and_gradient = value_and_gradient_of_q  # the closed form, stated on this class

    def _of_q(self, q: Tensor, gradient: bool) -> tuple[Tensor, Tensor | None]:
        """``L`` and ``∂L/∂R = Jᵀ c`` with ``c = ∂L/∂Q* = β(n − N_s p_β)``, from one solve and one transposed solve."""
        log_policy = self.log_policy(q)
        if not gradient:
            return self.choice_total(log_policy), None
        counts = self.data_scale * self.counts
        return self.choice_total(log_policy), self.beta * (counts - counts.sum(-1, keepdim=True) * log_policy.exp())

    def curvature(self, reward: Tensor, *, check: bool = True) -> BoltzmannCurvature:
        """The second derivative of ``L`` in the reward at ``reward``, inside its optimality region.

        Inside a region ``Q*`` is linear in the reward (``J``), so only the log-softmax curves:
        ``∇²_R L = Jᵀ (∂²L/∂Q²) J``. The returned object applies it to directions.
        """
        reward, _ = self.one_reward(reward, check)
        solution = self.optimal_q.solve(reward, check=False)  # centred inside, once: the softmax is shift-invariant
        probabilities = torch.softmax(self.beta * solution.q, dim=-1)
        totals = (self.data_scale * self.counts).sum(-1, keepdim=True)
        weights = (self.beta * self.beta) * totals * probabilities
        return BoltzmannCurvature(probabilities, weights, solution.linearization())


@dataclass(frozen=True)
class BoltzmannCurvature:
    """``∇²_R L`` of the Boltzmann likelihood at one reward: ``−Jᵀ W (I − Π) J`` per state.

    Attributes:
        probabilities: ``(S, A)`` the Boltzmann policy ``p_β``.
        weights: ``(S, A)`` ``β² N_s p_β(a|s)`` (``N_s`` the state's count, data scale included).
        linearization: ``J`` of the reward's region.
    """

    probabilities: Tensor
    weights: Tensor
    linearization: Linearization

    def _centred(self, dq: Tensor) -> Tensor:
        # centred per state first: the actions of a state share most of their J (the values they
        # lead to), and Σπg² − (Σπg)² would cancel those digits away
        return dq - (self.probabilities * dq).sum(-1, keepdim=True)

    def product(self, direction: Tensor) -> Tensor:
        """``∇²_R L · u`` for a reward direction ``u`` (one plain and one transposed solve)."""
        dq, _ = self.linearization.tangent(direction)
        return self.linearization.adjoint(-self.weights * self._centred(dq), None)

    def matrix(self, directions: Tensor) -> Tensor:
        """``Dᵀ ∇²_R L D`` ``(d, d)`` for reward directions ``D`` ``(d, S)`` or ``(d, S, A)`` (one multi-column solve).

        With ``G = J D`` and its per-state mean ``m_s = Σ_a π(a|s) G_sa``, this is
        ``−Σ_{s,a} w_sa (G_sa − m_s)(G_sa − m_s)ᵀ``. Memory: ``d·S·A`` numbers.
        """
        centred = self._centred_tangent(directions)
        return -(centred * self.weights.reshape(-1)) @ centred.t()

    def factor(self, directions: Tensor) -> Tensor:
        """``F`` ``(d, S·A)`` with ``Dᵀ ∇²_R L D = −F Fᵀ`` (up to rounding): the centred ``G`` scaled by ``√w``."""
        return self._centred_tangent(directions) * self.weights.reshape(-1).sqrt()

    def _centred_tangent(self, directions: Tensor) -> Tensor:
        g, _ = self.linearization.tangent(directions)
        return self._centred(g).reshape(g.shape[0], -1)
