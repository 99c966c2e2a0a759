r"""f_E: maximum (causal) entropy IRL (Ziebart et al. 2008; docs/math.md, MaxEnt f_E).

Implemented as the MaxEnt dual ``f_E(R) = Σ ρ̂_E R − αᵀV_soft(R)``, whose gradient is the classic
"empirical minus expected" visitation ``ρ̂_E − D_sa``, and ``log P(X | R) = β f_E``:

* ``horizon="match_data"`` (default): ``H`` = the longest demonstration;
  ``H`` soft backups from ``V_H = 0`` and the discounted forward pass ``Σ_{t<H} γ^t D_{sa,t}``, so
  that ``D_sa`` and ``ρ̂_E`` carry the same discounting and horizon.
* ``horizon="infinite"`` (variant (b), the authors' ``calLogLLH_MaxEnt.m``): the discounted soft
  fixed point and ``D = (I − γT_πᵀ)^{-1}α``, compared with the finite-horizon ``ρ̂_E``. With 50-step
  data at γ = 0.99 the totals differ (39.5 vs 100), which drives partition-feature weights to the
  lower bound; it is offered to reproduce that behaviour, not as a default.
* an int ``H``: a fixed finite horizon.

Backups are log-space (``logsumexp`` with max shift). The value is the true dual, not the
authors' ``log(a/b)`` expression, which is only meaningful through its gradient.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import MapIRLError
from torch_mapirl.likelihoods._base import Likelihood, mass_difference, state_action
from torch_mapirl.likelihoods._horizon import horizon_steps
from torch_mapirl.mdp import (
    CheckedReward,
    check_reward,
    forward_visitation,
    reward_columns,
    soft_backups,
    soft_value_iteration,
    split_offset,
    state_action_occupancy,
)

__all__ = ["MaxEntLikelihood"]


class MaxEntLikelihood(Likelihood):
    """The maximum-entropy likelihood ``exp(β f_E)``.

    Args:
        mdp (TabularMDP): The MDP (its ``initial`` is α).
        demonstrations (Demonstrations): Expert data.
        beta: β.
        horizon (str | int): ``"match_data"``, ``"infinite"`` or a positive int.
    """

    uses_optimal_q = False

    def __init__(self, mdp, demonstrations, *, beta: float = 1.0, horizon="match_data", **kwargs) -> None:
        super().__init__(mdp, demonstrations, beta=beta, **kwargs)
        self.horizon = horizon_steps(demonstrations, horizon)
        self.register_buffer("occupancy", demonstrations.occupancy(mdp))

    def soft_value(self, reward: Tensor) -> Tensor:
        """``αᵀV_soft(R)``, differentiable with gradient ``D_sa``."""
        return _SoftValue.apply(reward, self)

    def expected_occupancy(self, reward: Tensor) -> Tensor:
        """``D_sa``: the soft-optimal policy's discounted state-action occupancy ``(..., S, A)``."""
        checked = check_reward(self.mdp, reward.detach())
        return _expected_occupancy(self, _soft_policy(self, checked)[1], checked.batch)

    def forward(self, reward: Tensor) -> Tensor:
        """``β f_E(R) = β (Σ ρ̂_E R − αᵀV_soft(R))``.

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(...)``: one value per reward (0-dim for a single reward).
        """
        state_only = check_reward(self.mdp, reward).state_only
        # f_E(r + c) = f_E(r) + c·(Σρ̂_E − Σ_t γ^t): solve the centred reward, add the offset's share
        centred, offset = split_offset(self.mdp, reward)
        return self._dual(centred, offset, state_only, self.soft_value(centred))

    def _dual(self, centred: Tensor, offset: Tensor, state_only: bool, soft_value: Tensor) -> Tensor:
        """``β(Σ ρ̂_E R − αᵀV_soft(R))`` from the centred reward, its offset and ``αᵀV_soft`` (the formula, once)."""
        empirical = (self.occupancy * state_action(centred, self.mdp.num_actions, state_only)).sum(dim=(-2, -1))
        # the data's scale: the formula is per trajectory (mean feature counts)
        return self.data_scale * self.beta * (empirical - soft_value + offset * self.offset_slope())

    def value_and_gradient(
        self, reward: Tensor, *, gradient: bool = True, check: bool = True
    ) -> tuple[Tensor, Tensor | None]:
        """``β f_E(R)`` of one reward and its gradient ``β(ρ̂_E − D_sa)``, in one pass without autograd.

        What [`forward`][] and its backward compute (the same backups and forward pass), for
        callers that need both at once: ``fit_map`` and the samplers. See
        [`Likelihood.value_and_gradient`][torch_mapirl.likelihoods.Likelihood.value_and_gradient] for the arguments.

        Returns:
            ``(value, gradient)``: 0-dim, and shaped like ``reward`` (``None`` without ``gradient``).
        """
        reward, state_only = self.one_reward(reward, check)
        centred, offset = split_offset(self.mdp, reward)
        start_values, log_policy = _soft_policy(self, CheckedReward(centred, state_only, torch.Size()))
        value = self._dual(centred, offset, state_only, (start_values @ self.mdp.initial).reshape(()))
        if not gradient:
            return value, None
        expected = _expected_occupancy(self, log_policy, torch.Size())
        gradient = self.data_scale * self.beta * (self.occupancy - expected)
        return value, gradient.sum(-1) if state_only else gradient

    def offset_slope(self) -> float:
        """``k`` with ``f_E(R + c) = f_E(R) + k·c``: the data's discounted mass minus the model's.

        Zero when every demonstration is as long as the horizon; otherwise a constant added to
        the reward really changes f_E, as it does for any truncated estimate.
        """
        gamma = self.mdp.discount
        if self.horizon is None:
            model_mass = 1.0 / (1.0 - gamma)
        else:
            model_mass = float(self.horizon) if gamma == 1.0 else (1.0 - gamma**self.horizon) / (1.0 - gamma)
        return mass_difference(float(self.occupancy.sum()), model_mass)

    def extra_repr(self) -> str:
        """β, the number of trajectories and the horizon."""
        horizon = "infinite" if self.horizon is None else self.horizon
        return super().extra_repr() + f", horizon={horizon}"


def _soft_policy(likelihood: MaxEntLikelihood, reward: CheckedReward):
    """Start values ``(b, S)`` and log policies: ``(H, A, S, b)`` (finite) or ``(b, S, A)`` (infinite)."""
    mdp = likelihood.mdp
    if likelihood.horizon is None:
        result = soft_value_iteration(mdp, reward.tensor)
        S, A = mdp.num_states, mdp.num_actions
        return result.values.reshape(-1, S), result.log_policy.reshape(-1, S, A)
    q, values = soft_backups(mdp, reward_columns(mdp, reward), likelihood.horizon)
    return values[0].t(), q - values[:, None]


def _expected_occupancy(likelihood: MaxEntLikelihood, log_policy: Tensor, batch) -> Tensor:
    """``D_sa`` of shape ``(*batch, S, A)``."""
    mdp = likelihood.mdp
    S, A = mdp.num_states, mdp.num_actions
    if likelihood.horizon is None:
        occupancies = torch.stack([state_action_occupancy(mdp, p.exp()) for p in log_policy])
    else:  # softmax policies are valid by construction: no per-call policy check
        start = mdp.initial[:, None].expand(S, log_policy.shape[-1])
        occupancies = forward_visitation(mdp, log_policy.exp(), start, likelihood.horizon).permute(2, 1, 0)
    return occupancies.reshape(*batch, S, A)


class _SoftValue(torch.autograd.Function):
    """``R ↦ αᵀV_soft(R)`` with backward ``∂/∂R = D_sa`` (the expected visitation).

    First-order backward reuses the forward's log-policies and runs the forward visitation pass.
    Under ``create_graph=True`` (Hessians, Hessian-vector products) a finite horizon's backups
    are re-run with plain differentiable tensor ops, so the gradient ``D_sa`` carries its own
    graph; the infinite horizon's fixed point has no such graph and raises.
    """

    @staticmethod
    def forward(ctx, reward: Tensor, likelihood: MaxEntLikelihood):
        """``αᵀV_soft`` of every batch element."""
        checked = check_reward(likelihood.mdp, reward.detach())
        batch = checked.batch
        start_values, log_policy = _soft_policy(likelihood, checked)
        ctx.likelihood, ctx.state_only, ctx.dtype, ctx.batch = likelihood, checked.state_only, reward.dtype, batch
        ctx.save_for_backward(log_policy, reward)
        return (start_values @ likelihood.mdp.initial).reshape(batch).to(reward.dtype)

    @staticmethod
    def backward(ctx, grad_output: Tensor):
        """``grad_output · D_sa`` (summed over actions for a state reward)."""
        log_policy, reward = ctx.saved_tensors
        if torch.is_grad_enabled():
            return _differentiable_gradient(ctx.likelihood, reward, grad_output), None
        occupancy = _expected_occupancy(ctx.likelihood, log_policy, ctx.batch)
        grad = grad_output.to(occupancy.dtype)[..., None, None] * occupancy
        if ctx.state_only:
            grad = grad.sum(-1)
        return grad.to(ctx.dtype), None


def _differentiable_gradient(likelihood: MaxEntLikelihood, reward: Tensor, grad_output: Tensor) -> Tensor:
    """``grad_output · ∂(αᵀV_soft)/∂R`` with a graph of its own (finite horizon only)."""
    if likelihood.horizon is None:
        raise MapIRLError(
            "second derivatives of MaxEntLikelihood need a finite horizon (horizon='match_data' or an "
            "int); the infinite-horizon soft fixed point is solved without a differentiable graph"
        )
    with torch.enable_grad():
        value = _unrolled_soft_value(likelihood, reward)
        (grad,) = torch.autograd.grad(value, reward, grad_output, create_graph=True)
    return grad


def _unrolled_soft_value(likelihood: MaxEntLikelihood, reward: Tensor) -> Tensor:
    """``αᵀV_0`` after ``H`` soft backups from ``V_H = 0``, in plain differentiable ops."""
    mdp = likelihood.mdp
    checked = check_reward(mdp, reward)
    sa_reward = checked.state_action(mdp.num_actions)
    values = sa_reward.new_zeros(*checked.batch, mdp.num_states)
    for _ in range(likelihood.horizon):
        values = torch.logsumexp(sa_reward + mdp.discount * mdp.expected_next(values), dim=-1)
    return values @ mdp.initial
