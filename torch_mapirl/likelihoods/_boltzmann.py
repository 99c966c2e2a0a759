r"""The BIRL likelihood (Ramachandran & Amir 2007; Eq. 4; docs/math.md, Boltzmann likelihood f_B).

``log P(X | R) = Σ_{s,a} n(s, a) [β Q*(s, a) − log Σ_b exp(β Q*(s, b))]``

computed with a max-shifted log-softmax (stable for large ``β·Q``); the gradient flows through
the adjoint of [`OptimalQ`][torch_mapirl.OptimalQ], i.e. ``c(s, a) = β[n(s, a) − p_β(a|s) Σ_b n(s, b)]``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.likelihoods._choice import ChoiceLikelihood
from torch_mapirl.mdp import without_offset

__all__ = ["BoltzmannLikelihood"]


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
        return torch.log_softmax(self.beta * q, dim=-1)
