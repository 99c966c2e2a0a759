r"""The likelihoods' own part of the lean evaluation: ``L`` and ``∂L/∂R`` in one pass.

Each head takes the reward ``R`` (built by the lean evaluator, so already of the MDP's shape and
dtype), solves it with the likelihood's ``OptimalQ`` (the region cache as usual) and writes
out the likelihood and its reward gradient: the cotangents ``∂L/∂Q*`` and ``∂L/∂V*`` go back
through the adjoint of Theorem 3 (one transposed solve), plus any term in ``R`` itself. The
formulas are those of the likelihood modules, which remain the reference (tests compare both):

* Boltzmann f_B: ``L = Σ n log softmax(βQ)``, ``∂L/∂Q = β(n − N_s π)``; also its curvature in
  ``Q``, for Hessians (the only head with one: inside a region only the log-softmax curves);
* policy matching f_J: ``L = −β Σ μ̂(s)(J − π̂)²`` with ``J = softmax(β_J Q)``;
* value gap f_V (MMP): ``L = −β ξ^q``, ``ξ = max(0, αᵀV* − Σρ̂R)``, solved on the centred reward;
* game value f_G: piecewise constant, so its gradient is zero (the module's, too);
* MaxEnt f_E: no ``Q*``; the module's own one-pass value and gradient (soft backups, then the
  forward visitation), without its autograd Function.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.likelihoods import (
    BoltzmannLikelihood,
    GameLikelihood,
    MaxEntLikelihood,
    PolicyMatchingLikelihood,
    ValueLikelihood,
)
from torch_mapirl.mdp import split_offset
from torch_mapirl.qstar import linearization_of

__all__ = ["head_of", "has_head", "BoltzmannHead"]


class _Head:
    """What every head holds: the likelihood, its solver and the likelihood's scale ``aggregate·β``."""

    def __init__(self, likelihood) -> None:
        self.likelihood, self.solver = likelihood, likelihood.optimal_q
        self.scale = likelihood.data_scale * likelihood.beta

    def solve(self, reward: Tensor):
        """The solution of ``reward`` (trusted: the evaluator built it)."""
        return self.solver._solve_all(reward, trusted=True)

    def reward_gradient(self, solution, grad_q: Tensor, grad_values: Tensor | None = None) -> Tensor:
        """``Jᵀ(∂L/∂Q, ∂L/∂V)``: one transposed solve with the solution's region."""
        return linearization_of(self.solver, solution, self.solver.mdp.dtype).adjoint(grad_q, grad_values)


class BoltzmannHead(_Head):
    """BIRL's ``Σ n(s, a) log softmax_a(βQ*)``."""

    def __init__(self, likelihood: BoltzmannLikelihood) -> None:
        super().__init__(likelihood)
        self.beta = likelihood.beta
        self.counts = likelihood.data_scale * likelihood.counts
        self.state_totals = self.counts.sum(-1, keepdim=True)

    def value_and_gradient(self, reward: Tensor) -> tuple[Tensor, Tensor]:
        """``(L, ∂L/∂R)``; the solver centres the reward, and the log-softmax is shift-invariant per state."""
        solution = self.solve(reward)
        log_policy = torch.log_softmax(self.beta * solution.q, dim=-1)
        grad_q = self.beta * (self.counts - self.state_totals * log_policy.exp())
        return (self.counts * log_policy).sum(), self.reward_gradient(solution, grad_q)

    def value(self, reward: Tensor) -> Tensor:
        """``L`` alone (no adjoint solve)."""
        return (self.counts * torch.log_softmax(self.beta * self.solve(reward).q, dim=-1)).sum()

    def policy(self, q: Tensor) -> Tensor:
        """``π = softmax(βQ)``, the weights of the curvature."""
        return torch.softmax(self.beta * q, dim=-1)

    def curvature_of_q(self, probabilities: Tensor, dq: Tensor) -> Tensor:
        """``∂²L/∂Q² · dQ = −β² N_s π ⊙ (dQ − (π·dQ)_s)``, batched over leading dims of ``dq``."""
        mean = (probabilities * dq).sum(-1, keepdim=True)
        return -(self.beta * self.beta) * self.state_totals * probabilities * (dq - mean)

    def curvature_weights(self, probabilities: Tensor) -> Tensor:
        """``β² N_s π(a|s)``: the Hessian is ``−Σ w (G − m)(G − m)ᵀ`` in these."""
        return (self.beta * self.beta) * self.state_totals * probabilities


class _PolicyMatchingHead(_Head):
    """``−β Σ_{s,a} μ̂(s) (J − π̂)²`` with ``J = softmax(β_J Q*)``."""

    def __init__(self, likelihood: PolicyMatchingLikelihood) -> None:
        super().__init__(likelihood)
        self.policy_beta = likelihood.policy_beta
        self.weights = self.scale * likelihood.visitation[:, None]
        self.target = likelihood.empirical_policy

    def value_and_gradient(self, reward: Tensor) -> tuple[Tensor, Tensor]:
        """``(L, ∂L/∂R)``; ``∂L/∂Q = β_J J ⊙ (g − (J·g)_s)`` with ``g = ∂L/∂J = −2βμ̂(J − π̂)``."""
        solution = self.solve(reward)
        boltzmann = torch.softmax(self.policy_beta * solution.q, dim=-1)
        gap = boltzmann - self.target
        g = -2.0 * self.weights * gap
        grad_q = self.policy_beta * boltzmann * (g - (boltzmann * g).sum(-1, keepdim=True))
        return -(self.weights * gap * gap).sum(), self.reward_gradient(solution, grad_q)

    def value(self, reward: Tensor) -> Tensor:
        """``L`` alone."""
        gap = torch.softmax(self.policy_beta * self.solve(reward).q, dim=-1) - self.target
        return -(self.weights * gap * gap).sum()


class _ValueHead(_Head):
    """MMP's ``−β ξ^q`` with the slack ``ξ = max(0, −f_V)`` and ``f_V = Σρ̂R − αᵀV*(R)``."""

    def __init__(self, likelihood: ValueLikelihood) -> None:
        super().__init__(likelihood)
        self.mdp, self.power = likelihood.mdp, likelihood.power
        self.slope = likelihood.offset_slope()
        # ρ̂ as the reward is laid out: per state for a state reward, per state-action otherwise
        self.occupancies = {1: likelihood.occupancy.sum(-1), 2: likelihood.occupancy}

    def _slack(self, reward: Tensor):
        # as the module: solve the centred reward and add the offset's share, f(r + c) = f(r) + k·c
        centred, offset = split_offset(self.mdp, reward)
        solution = self.solve(centred)
        occupancy = self.occupancies[reward.dim()]
        gap = (occupancy * centred).sum() - solution.values @ self.mdp.initial + offset * self.slope
        return solution, occupancy, -gap

    def value_and_gradient(self, reward: Tensor) -> tuple[Tensor, Tensor]:
        """``(L, ∂L/∂R)``: ``∂f_V/∂R = ρ̂ − Jᵀ(0, α)``, through the slack where it is active."""
        solution, occupancy, minus_gap = self._slack(reward)
        slack = torch.clamp(minus_gap, min=0.0)
        value = -self.scale * slack**self.power
        # torch's clamp passes the gradient at the bound too, and d ξ^q/dξ = q ξ^(q−1)
        active = bool(minus_gap >= 0)
        d_gap = self.scale * self.power * slack ** (self.power - 1) if active else slack.new_zeros(())
        S, A = self.mdp.num_states, self.mdp.num_actions
        grad_values = -d_gap * self.mdp.initial
        through_q = self.reward_gradient(solution, reward.new_zeros(S, A), grad_values)
        return value, through_q + d_gap * occupancy

    def value(self, reward: Tensor) -> Tensor:
        """``L`` alone."""
        return -self.scale * torch.clamp(self._slack(reward)[2], min=0.0) ** self.power


class _GameHead(_Head):
    """MWAL's game value: piecewise constant in ``R``, with the module's zero gradient."""

    def value_and_gradient(self, reward: Tensor) -> tuple[Tensor, Tensor]:
        """``(L, 0)``."""
        return self.value(reward), torch.zeros_like(reward)

    def value(self, reward: Tensor) -> Tensor:
        """``β f_G(R)``, from the module's own computation (the region's occupancy)."""
        return self.scale * self.likelihood.game_value(reward).to(reward.dtype)


class _MaxEntHead(_Head):
    """MaxEnt's dual ``β(Σρ̂R − αᵀV_soft(R))``: soft backups and a forward pass, no ``Q*``."""

    def __init__(self, likelihood: MaxEntLikelihood) -> None:
        self.likelihood, self.solver = likelihood, None

    def value_and_gradient(self, reward: Tensor) -> tuple[Tensor, Tensor]:
        """``(L, ∂L/∂R = β(ρ̂_E − D_sa))`` from the module's one-pass method."""
        return self.likelihood.value_and_gradient(reward)

    def value(self, reward: Tensor) -> Tensor:
        """``L`` (the forward pass is part of its gradient; the value alone skips it)."""
        with torch.no_grad():
            return self.likelihood(reward)


_HEADS = {
    BoltzmannLikelihood: BoltzmannHead,
    PolicyMatchingLikelihood: _PolicyMatchingHead,
    ValueLikelihood: _ValueHead,
    GameLikelihood: _GameHead,
    MaxEntLikelihood: _MaxEntHead,
}


def head_of(likelihood):
    """The head of ``likelihood`` when it is one of the library's own on ``Q*`` (not a subclass), else ``None``."""
    head = _HEADS.get(type(likelihood))
    return None if head is None else head(likelihood)


def has_head(likelihood) -> bool:
    """Whether [`head_of`][] gives a head for ``likelihood``."""
    return type(likelihood) in _HEADS
