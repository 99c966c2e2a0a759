"""The shared form of the Boltzmann and soft-choice likelihoods: observed choices under a policy.

Both are ``Σ_{s,a} n(s, a) log π(a|s)``, a sum over the demonstrated (state, action) pairs of the
log-probability that a policy of the reward gives them: BIRL's ``π = softmax(βQ*)`` and the
dynamic logit's ``π = exp((Q_soft − V_soft)/σ)``. The per-choice terms are what robust
standard errors score (`estimates`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.likelihoods._base import Likelihood

__all__ = ["ChoiceLikelihood"]


class ChoiceLikelihood(Likelihood):
    """``Σ_{s,a} n(s, a) log π(a|s)`` for the policy of [`log_choice_probabilities`][].

    Subclasses implement [`log_choice_probabilities`][]; the counts ``n`` are a buffer.

    Attributes:
        counts: ``(S, A)`` choice counts ``n(s, a)``.
    """

    native_aggregate = "sum"  # a sum over the observed (s, a) pairs

    def __init__(self, mdp, demonstrations, **kwargs) -> None:
        super().__init__(mdp, demonstrations, **kwargs)
        self.register_buffer("counts", demonstrations.counts(mdp))

    def log_choice_probabilities(self, reward: Tensor) -> Tensor:
        """``log π(a|s)`` of the reward: ``(..., S, A)``, differentiable (what a subclass states)."""
        raise NotImplementedError(
            f"{type(self).__name__} must implement log_choice_probabilities(reward) -> (..., S, A) log "
            "probabilities: ChoiceLikelihood is abstract (BoltzmannLikelihood and SoftChoiceLikelihood implement it)"
        )

    def choice_jacobian(self, reward: Tensor, pairs: Tensor) -> Tensor:
        """``∂ log π(a_k|s_k) / ∂reward`` for ``K`` flat pairs ``pairs[k] = s_k·A + a_k``, in one batch.

        What per-choice scores pull back through the reward model (``mi.estimate``). The default
        is ``torch.func.jacrev`` of [`log_choice_probabilities`][] (one vmapped backward pass,
        which ``OptimalQ``'s adjoint takes as a batch of cotangents); a subclass with a cheaper
        multi-right-hand-side form overrides it.

        Args:
            reward: One reward ``(S,)`` or ``(S, A)``.
            pairs: ``(K,)`` int64 flat indices into ``(S, A)``.

        Returns:
            ``(K, *reward.shape)``, detached.
        """

        def chosen(r: Tensor) -> Tensor:
            return self.log_choice_probabilities(r).reshape(-1)[pairs]

        return torch.func.jacrev(chosen)(reward.detach()).detach()

    def forward(self, reward: Tensor) -> Tensor:
        """``Σ_{s,a} n(s, a) log π(a|s)`` (scaled by the data's count for ``aggregate="mean"``).

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(...)``: one value per reward (0-dim for a single reward).
        """
        return self.choice_total(self.log_choice_probabilities(reward))

    def choice_total(self, log_probabilities: Tensor) -> Tensor:
        """``Σ_{s,a} n(s, a) log π(a|s)`` of given log choice probabilities ``(..., S, A)`` (the formula, once)."""
        return (self.data_scale * self.counts * log_probabilities).sum(dim=(-2, -1))
