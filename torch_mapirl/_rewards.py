r"""Reward models: ``nn.Module``s whose ``forward()`` returns a reward tensor ``(S,)`` or ``(S, A)``.

[`LinearReward`][] is ``R = Φw`` (docs/math.md, Shapes and conventions), the model of every experiment in the paper;
[`TabularReward`][] holds the reward itself; [`ScaledReward`][] multiplies another model's reward by
a learned ``β`` (the expert's rationality, sampled with θ). Any other module whose ``forward()`` returns a
reward tensor (for example a small network over the features) works with
[`LogPosterior`][torch_mapirl.LogPosterior] in the same way.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from torch_mapirl._arguments import check_int, check_positive
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP, csr

__all__ = ["LinearReward", "TabularReward", "ScaledReward"]


class LinearReward(nn.Module):
    r"""``R = Φ w`` with a learnable weight ``w`` of shape ``(K,)``.

    Args:
        features (TabularMDP | Tensor): An MDP (its features are used) or a feature tensor: ``(S, K)`` state features
            (dense or sparse) or ``(S, A, K)`` dense state-action features.
        weight: Initial weight ``(K,)``; zeros by default.

    Attributes:
        weight: ``nn.Parameter`` of shape ``(K,)``.
    """

    def __init__(self, features, weight: Tensor | None = None) -> None:
        super().__init__()
        if isinstance(features, TabularMDP):
            if features.features is None:
                raise ArgumentError(
                    "LinearReward needs features, but the MDP has none: use TabularReward(mdp) for one "
                    "reward per state, or build the MDP with features (TabularMDP(..., features=Φ), "
                    "or to_tabular_mdp(env, features=Φ) for a gymnasium env)"
                )
            if features.feature_kind != "state" and features.features.layout != torch.strided:
                raise ArgumentError("pass sparse state-action features as a dense (S, A, K) tensor")
            features = features.features
        if not isinstance(features, Tensor) or features.dim() not in (2, 3):
            raise ArgumentError(
                "features must be an MDP or a (S, K) / (S, A, K) tensor; got "
                f"{getattr(features, 'shape', type(features).__name__)}"
            )
        if features.layout != torch.strided and features.dim() != 2:
            raise ArgumentError("sparse features must be 2-D (S, K)")
        if features.layout == torch.sparse_coo:
            coo = features.coalesce()
            features = csr.csr_from_coo(coo.indices()[0], coo.indices()[1], coo.values(), tuple(coo.shape))
        self.features = features
        # transposed once, for every backward pass (and outside any torch.func transform)
        self._features_t = csr.transpose(features) if features.layout == torch.sparse_csr else None
        self.num_features = int(features.shape[-1])
        if weight is None:
            weight = torch.zeros(self.num_features, dtype=features.dtype, device=features.device)
        weight = torch.as_tensor(weight, dtype=features.dtype, device=features.device)
        if tuple(weight.shape) != (self.num_features,):
            raise ArgumentError(
                f"weight must have shape ({self.num_features},) to match features; got {tuple(weight.shape)}"
            )
        self.weight = nn.Parameter(weight.clone())

    def forward(self) -> Tensor:
        """The reward ``Φ w``: ``(S,)`` for state features, ``(S, A)`` for state-action features."""
        return self.reward_at(self.weight)

    def reward_at(self, weight: Tensor) -> Tensor:
        """``Φ weight`` for any weight ``(K,)`` (e.g. the true one), without touching ``self.weight``.

        The reward model's map, stated once: [`forward`][] is ``reward_at(self.weight)``, and the
        closed-form evaluation calls it on a detached θ (no graph is then built).
        """
        features = self.features
        weight = weight.to(dtype=features.dtype, device=features.device)
        if features.layout != torch.sparse_csr:
            return features @ weight
        if weight.requires_grad or torch._C._functorch.is_functorch_wrapped_tensor(weight):
            return csr.product(features, weight, self._features_t)  # differentiable, under torch.func too
        # a detached weight (the closed-form evaluation): the product's own kernel, without its
        # autograd node, whose argument binding costs more than the product at these sizes
        return csr.multiply(features, weight)

    def pull_back(self, grad_reward: Tensor) -> Tensor:
        """``(∂R/∂w)ᵀ g = Φᵀ g``: the gradient in ``w`` of a function whose reward gradient is ``g``.

        Args:
            grad_reward: ``(S,)`` or ``(S, A)``, shaped like the reward.

        Returns:
            ``(K,)``.
        """
        features = self.features
        if features.dim() == 3:
            return torch.einsum("sak,sa->k", features, grad_reward)
        if features.layout == torch.sparse_csr:
            return self._features_t @ grad_reward
        return features.t() @ grad_reward

    def reward_jacobian(self) -> Tensor:
        """``∂R/∂w_k`` for every k, stacked and dense: ``(K, S)`` or ``(K, S, A)`` (the columns of Φ)."""
        features = self.features
        dense = features.to_dense() if features.layout == torch.sparse_csr else features
        return dense.movedim(-1, 0)

    def _apply(self, fn, recurse=True):
        # Module.to() would widen a CSR matrix's int32 indices; move it by hand instead.
        super()._apply(fn, recurse)
        if self.features.layout == torch.sparse_csr:
            probe = fn(torch.zeros((), dtype=self.features.dtype, device=self.features.device))
            self.features = csr.to_device(self.features, probe.device, probe.dtype)
            self._features_t = csr.transpose(self.features)
        else:
            self.features = fn(self.features)
        return self

    def extra_repr(self) -> str:
        """The number of features and the shape of the feature matrix."""
        return f"num_features={self.num_features}, features={tuple(self.features.shape)}"


class TabularReward(nn.Module):
    """A free reward per state ``(S,)`` or per state-action pair ``(S, A)``.

    Args:
        num_states: S.
        num_actions: A for a state-action reward, or ``None`` for a state reward.
        init: Optional initial reward of the right shape (zeros by default).
        dtype: Floating dtype of the parameter.

    Attributes:
        weight: ``nn.Parameter`` holding the reward.
    """

    def __init__(
        self,
        num_states: int,
        num_actions: int | None = None,
        *,
        init: Tensor | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        if isinstance(num_states, TabularMDP):
            raise ArgumentError(
                "num_states must be an int; got a TabularMDP: pass TabularReward(mdp.num_states) for a state reward "
                "or TabularReward(mdp.num_states, mdp.num_actions) for a state-action reward"
            )
        check_int(num_states, "num_states")
        check_int(num_actions, "num_actions", allow_none=True)
        shape = (num_states,) if num_actions is None else (num_states, num_actions)
        if init is None:
            init = torch.zeros(shape, dtype=dtype)
        init = torch.as_tensor(init, dtype=dtype)
        if tuple(init.shape) != shape:
            raise ArgumentError(f"init must have shape {shape}; got {tuple(init.shape)}")
        self.weight = nn.Parameter(init.clone())

    def forward(self) -> Tensor:
        """The reward tensor itself."""
        return self.weight

    def reward_at(self, weight: Tensor) -> Tensor:
        """The reward for another parameter value: the value itself."""
        return weight.to(self.weight.dtype)

    def pull_back(self, grad_reward: Tensor) -> Tensor:
        """``(∂R/∂w)ᵀ g = g``: the reward gradient is the parameter's gradient."""
        return grad_reward.to(self.weight.dtype)

    def reward_jacobian(self) -> Tensor:
        """``∂R/∂w_k`` for every entry k of the reward, stacked: ``(d, *weight.shape)``, the identity."""
        weight = self.weight
        return torch.eye(weight.numel(), dtype=weight.dtype, device=weight.device).view(-1, *weight.shape)


class ScaledReward(nn.Module):
    r"""``R = β · R_base``, with ``log β`` learned beside the base model's parameters.

    The Boltzmann likelihood is ``softmax(β Q*(R))`` and ``Q*`` is positively homogeneous,
    ``β Q*(R) = Q*(β R)``, so the expert's rationality ``β`` is a scale of the reward: with
    ``BoltzmannLikelihood(mdp, demos, beta=1.0)`` this model's ``β`` *is* the likelihood's ``β``,
    and ``fit_map``, ``laplace`` and ``sample_posterior`` learn it jointly with θ at the cost of one
    ``Q*`` solve per evaluation, as before (a step that changes ``β`` alone keeps the optimal policy,
    so the region cache holds it). ``β`` is identified only through the prior on the base
    parameters' scale (``β R`` and ``(cβ)(R/c)`` explain the data equally): give both a proper prior,
    one ``loc`` and ``scale`` per coordinate (a Gaussian on ``log β`` is a log-normal ``β``)::

        model = mi.ScaledReward(mi.LinearReward(mdp))
        d = mdp.num_features
        prior = mi.GaussianPrior(loc=[math.log(5.0)] + [0.0] * d, scale=[1.0] + [1.0] * d)
        posterior = mi.LogPosterior(model, prior, mi.BoltzmannLikelihood(mdp, demos, beta=1.0))

    (With another likelihood it is a plain scale of the reward: ``f_E``,
    ``f_J``, ``f_V``, ``f_G`` and the soft choice are not homogeneous in that way.)

    θ is ``(log β, base parameters…)``: ``log_beta`` is the first coordinate.

    Args:
        base (nn.Module): A reward model (``forward()`` returns ``(S,)`` or ``(S, A)``).
        beta: The initial ``β > 0``.

    Attributes:
        base: The base model.
        log_beta: ``nn.Parameter`` of shape ``(1,)``.
    """

    def __init__(self, base: nn.Module, beta: float = 1.0) -> None:
        super().__init__()
        if not isinstance(base, nn.Module):
            raise ArgumentError(f"base must be a reward model (an nn.Module); got {type(base).__name__}")
        if isinstance(base, ScaledReward):
            raise ArgumentError("base is a ScaledReward already: one β per reward (β₁β₂ is not identified)")
        beta = check_positive(beta, "beta")
        reference = next(base.parameters(), None)
        dtype = torch.float64 if reference is None else reference.dtype
        device = None if reference is None else reference.device
        self.log_beta = nn.Parameter(torch.tensor([math.log(beta)], dtype=dtype, device=device))
        self.base = base

    @property
    def beta(self) -> float:
        """The current ``β = exp(log_beta)``."""
        return float(self.log_beta.detach().exp())

    def forward(self) -> Tensor:
        """``exp(log_beta) · base()``, shaped like the base reward."""
        return self.log_beta.exp() * self.base()
