r"""The soft-choice (dynamic discrete choice) likelihood (docs/math.md, Soft choice f_C).

A stationary agent with reward ``r(s, a)``, i.i.d. type-1 extreme-value shocks of scale σ and
discount γ chooses by the logit rule of its soft values:

``V(s) = σ log Σ_a exp(Q(s, a)/σ)``,  ``Q = r + γTV``,  ``π(a|s) = exp((Q(s, a) − V(s))/σ)``,

and the log-likelihood of observed choices is ``Σ_n log π(a_n | s_n) = Σ_{s,a} n(s, a) log π(a|s)``.
This is Rust's (1987) nested-fixed-point model and maximum-causal-entropy IRL at the infinite
horizon. ``V`` is found by Newton's method (soft policy iteration), warm-started from the last
evaluation's fixed point, so γ = 0.9999 costs a handful of linear solves. The gradient is one
adjoint solve with the soft policy's matrix, the structure of Theorem 3:

``∂/∂r(s, a) = G(s, a)/σ + π(a|s) y(s)``,  ``(I − γT^π)ᵀ y = (γTᵀG − Σ_a G(·, a))/σ``

for an output gradient ``G`` of ``log π``. Second derivatives (``mi.laplace``) differentiate two
Newton steps taken from the detached fixed point: each step squares the error of its input, so
the unrolled values agree with the fixed point to fourth order in the reward and their first and
second derivatives are exact.
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int, check_positive, check_tolerance
from torch_mapirl.errors import ConvergenceWarning, MapIRLError
from torch_mapirl.likelihoods import ChoiceLikelihood
from torch_mapirl.mdp import (
    SWEEP_RTOL,
    check_reward,
    factorize_policy,
    soft_newton_fixed_point,
    split_offset,
    without_offset,
)

__all__ = ["SoftChoiceLikelihood"]

# Second derivatives build dense (S, S) policy matrices; past this many states they would not fit.
_DENSE_SECOND_ORDER_LIMIT = 4096


class SoftChoiceLikelihood(ChoiceLikelihood):
    r"""The dynamic discrete choice (logit) likelihood ``Σ_n log π_soft(a_n | s_n)``.

    Every observed (state, action) pair counts once: the data may be trajectories or a panel of
    pairs ([`from_pairs`][torch_mapirl.data.Demonstrations.from_pairs],
    [`from_table`][torch_mapirl.data.Demonstrations.from_table]). The MDP's discount is the
    agent's (Rust's β); γ = 0 gives the static logit ``softmax(r(s, ·)/σ)``.

    Args:
        mdp (TabularMDP): The MDP, with the transitions the agent expects.
        demonstrations (Demonstrations): The observed choices.
        temperature: σ > 0, the scale of the choice shocks (Rust normalizes it to 1).
        rtol: Stopping tolerance of the fixed point's residual, relative to ``max(‖V‖∞, ‖r‖∞)``
            (default 1e-12 in float64).
        max_iterations: Cap on Newton steps per evaluation (default 100).
        backend: Linear-solve backend of the Newton steps and the adjoint.
        aggregate: ``"sum"`` (the log-likelihood) or ``"mean"`` (per observed choice).

    Raises:
        ArgumentError: A temperature that is not a positive number, or a bad tolerance or cap.
        DemonstrationError: A state or action outside the MDP.

    Attributes:
        counts: ``(S, A)`` choice counts ``n(s, a)``.
        last_iterations: Newton steps of the last evaluation (of its last batch element).
    """

    uses_optimal_q = False

    def __init__(
        self,
        mdp,
        demonstrations,
        *,
        temperature: float = 1.0,
        rtol: float | None = None,
        max_iterations: int = 100,
        backend: str = "auto",
        aggregate: str = "sum",
    ) -> None:
        super().__init__(mdp, demonstrations, beta=1.0, aggregate=aggregate)
        mdp.require_discounted("SoftChoiceLikelihood (the stationary soft values need γ < 1)")
        self.temperature = check_positive(temperature, "temperature")
        self.rtol = SWEEP_RTOL[mdp.dtype] if rtol is None else check_tolerance(rtol, "rtol")
        self.max_iterations = check_int(max_iterations, "max_iterations")
        self.backend = backend
        self._last_iterations = 0  # per-evaluation state: private, so no checkpoint fingerprints it
        self._start: Tensor | None = None  # the last fixed point (of the centred reward): a warm start

    @property
    def last_iterations(self) -> int:
        """Newton steps of the last evaluation (of its last batch element)."""
        return self._last_iterations

    def data_count(self) -> int:
        """N, the number of observed choices (what ``aggregate="mean"`` averages over)."""
        return self.demonstrations.total_steps

    def log_choice_probabilities(self, reward: Tensor) -> Tensor:
        """``log π_soft(a|s)`` of the reward: ``(..., S, A)``, differentiable (adjoint backward).

        Args:
            reward: ``(..., S)`` or ``(..., S, A)``.

        Returns:
            ``(..., S, A)`` log choice probabilities; each row log-sums to 0.
        """
        checked = check_reward(self.mdp, reward)
        sa_reward = checked.state_action(self.mdp.num_actions)
        return _SoftChoice.apply(sa_reward, self)

    def choice_jacobian(self, reward: Tensor, pairs: Tensor) -> Tensor:
        """``∂ log π(a_k|s_k) / ∂reward`` for ``K`` flat pairs by one multi-right-hand-side adjoint solve.

        The backward's formula with the one-hot output gradients ``G_k = e_{s_k a_k}`` as the
        ``K`` columns of one transposed solve with the soft policy's factorization.

        Args:
            reward: One reward ``(S,)`` or ``(S, A)``.
            pairs: ``(K,)`` int64 flat indices into ``(S, A)``.

        Returns:
            ``(K, *reward.shape)``, detached.
        """
        mdp, sigma = self.mdp, self.temperature
        S, A = mdp.num_states, mdp.num_actions
        with torch.no_grad():
            policy = self.log_choice_probabilities(reward.detach()).exp()
            one_hot = torch.zeros(pairs.numel(), S * A, dtype=mdp.dtype, device=mdp.device)
            one_hot[torch.arange(pairs.numel(), device=mdp.device), pairs] = 1.0
            one_hot = one_hot.view(-1, S, A)
            rhs = (mdp.discount * mdp.expected_previous(one_hot) - one_hot.sum(-1)) / sigma  # (K, S)
            factorization = factorize_policy(mdp, policy, self.backend, validate=False)
            y = factorization.solve(rhs.t().contiguous(), transpose=True).t()  # (K, S)
            jacobian = one_hot / sigma + policy * y[:, :, None]
        return (jacobian.sum(-1) if reward.dim() == 1 else jacobian).to(reward.dtype)

    def fixed_point(self, sa_reward: Tensor) -> tuple[Tensor, Tensor]:
        """``(Q, V)`` of one ``(S, A)`` reward (detached), warm-started from the previous call.

        Args:
            sa_reward: ``(S, A)`` reward on the MDP's dtype and device.

        Returns:
            ``(Q, V)``: ``(S, A)`` soft action values and ``(S,)`` soft values.

        Raises:
            ConvergenceWarning: (warned) the cap was reached before the tolerance.
        """
        q, values, shift = self._centred_fixed_point(sa_reward)
        return q + shift, values + shift

    def _centred_fixed_point(self, sa_reward: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``(Q − c', V − c', c')`` with ``c' = c/(1 − γ)`` for the reward's mid-range ``c``.

        ``log π = (Q − V)/σ`` is taken from the centred values: at γ = 0.9999 the shift is
        10⁴ times the reward, and subtracting two shifted values would cost that many ulps.
        """
        sa_reward = sa_reward.detach()
        centred, centre = split_offset(self.mdp, sa_reward)  # the mid-range only shifts V by centre/(1 − γ)
        start = self._start if self._start is not None and self._start.shape[0] == self.mdp.num_states else None
        q, values, iterations, converged = soft_newton_fixed_point(
            self.mdp,
            centred,
            temperature=self.temperature,
            gamma=self.mdp.discount,
            rtol=self.rtol,
            max_iterations=self.max_iterations,
            backend=self.backend,
            start=start,
        )
        if not converged:
            warnings.warn(
                f"SoftChoiceLikelihood: the soft fixed point reached max_iterations={self.max_iterations} "
                f"before rtol={self.rtol:g}",
                ConvergenceWarning,
                stacklevel=4,
            )
        self._start, self._last_iterations = values.detach(), iterations
        return q, values, centre / (1.0 - self.mdp.discount)

    def _apply(self, fn, recurse=True):
        self._start = None  # a warm start on the old device or dtype would not fit the moved MDP
        return super()._apply(fn, recurse)

    def extra_repr(self) -> str:
        """σ, the number of observed choices and the aggregation."""
        return (
            f"temperature={self.temperature}, discount={self.mdp.discount}, "
            f"choices={self.data_count()}, aggregate={self.aggregate!r}"
        )


class _SoftChoice(torch.autograd.Function):
    """``r ↦ log π_soft`` with the adjoint backward of the module docstring."""

    @staticmethod
    def forward(ctx, sa_reward: Tensor, likelihood: SoftChoiceLikelihood):
        """Solve every batch element and keep its policy and factorization for the backward."""
        mdp = likelihood.mdp
        S, A = mdp.num_states, mdp.num_actions
        flat = sa_reward.detach().reshape(-1, S, A)
        log_policies = []
        for reward in flat:
            q, values, _ = likelihood._centred_fixed_point(reward)
            log_policies.append((q - values[:, None]) / likelihood.temperature)
        log_policy = torch.stack(log_policies)
        ctx.likelihood, ctx.factorizations = likelihood, {}
        ctx.save_for_backward(sa_reward, log_policy.exp())
        return log_policy.reshape(sa_reward.shape)

    @staticmethod
    def backward(ctx, grad_output: Tensor):
        """``G/σ + π ⊙ y`` per batch element, ``y`` from one transposed solve."""
        sa_reward, policies = ctx.saved_tensors
        likelihood = ctx.likelihood
        if torch.is_grad_enabled():
            return _differentiable_gradient(likelihood, sa_reward, grad_output), None
        mdp, sigma = likelihood.mdp, likelihood.temperature
        S, A = mdp.num_states, mdp.num_actions
        grads = []
        for i, (policy, weight) in enumerate(zip(policies, grad_output.reshape(-1, S, A).to(mdp.dtype), strict=True)):
            rhs = (mdp.discount * mdp.expected_previous(weight) - weight.sum(-1)) / sigma
            # kept for repeated backward passes through one graph (per-choice scores)
            if i not in ctx.factorizations:
                ctx.factorizations[i] = factorize_policy(mdp, policy, likelihood.backend, validate=False)
            y = ctx.factorizations[i].solve(rhs, transpose=True)
            grads.append(weight / sigma + policy * y[:, None])
        return torch.stack(grads).reshape(sa_reward.shape).to(grad_output.dtype), None


def _differentiable_gradient(likelihood: SoftChoiceLikelihood, sa_reward: Tensor, grad_output: Tensor) -> Tensor:
    """``grad_output · ∂log π/∂r`` with a graph of its own, from two unrolled Newton steps."""
    mdp = likelihood.mdp
    if mdp.num_states > _DENSE_SECOND_ORDER_LIMIT:
        raise MapIRLError(
            f"second derivatives of SoftChoiceLikelihood build dense ({mdp.num_states}, {mdp.num_states}) "
            f"policy matrices; they are limited to {_DENSE_SECOND_ORDER_LIMIT} states"
        )
    with torch.enable_grad():
        log_policy = _unrolled_log_policy(likelihood, sa_reward)
        (grad,) = torch.autograd.grad(log_policy, sa_reward, grad_output, create_graph=True)
    return grad


def _unrolled_log_policy(likelihood: SoftChoiceLikelihood, sa_reward: Tensor) -> Tensor:
    """``log π`` after two differentiable Newton steps from the detached fixed point(s)."""
    mdp, sigma, gamma = likelihood.mdp, likelihood.temperature, likelihood.mdp.discount
    S, A = mdp.num_states, mdp.num_actions
    transitions = mdp.dense_transitions().to(sa_reward.dtype)
    eye = torch.eye(S, dtype=sa_reward.dtype, device=sa_reward.device)
    outputs = []
    for reward in sa_reward.reshape(-1, S, A):
        # centred by a detached constant: log π is exactly invariant to it, and V stays of the reward's size
        reward = without_offset(mdp, reward)
        values = likelihood._centred_fixed_point(reward)[1]
        for _ in range(2):
            q = reward + gamma * torch.einsum("sat,t->sa", transitions, values)
            backed_up = sigma * torch.logsumexp(q / sigma, dim=-1)
            policy = torch.softmax(q / sigma, dim=-1)
            system = eye - gamma * torch.einsum("sa,sat->st", policy, transitions)
            values = values + torch.linalg.solve(system, backed_up - values)
        q = reward + gamma * torch.einsum("sat,t->sa", transitions, values)
        outputs.append(torch.log_softmax(q / sigma, dim=-1))
    return torch.stack(outputs).reshape(sa_reward.shape)
