r"""NatPM: policy matching with the natural gradient (Neu & Szepesvári 2007; docs/math.md, PlainPM and NatPM).

The objective is ``f_J(w) = −Σ μ̂_E(s)(J(s, a; w) − π̂_E(s, a))²`` with ``J = softmax(β_J Q*(Φw))``
(as [`PolicyMatchingLikelihood`][torch_mapirl.PolicyMatchingLikelihood]). The natural gradient preconditions the
gradient ``g = ∇_w f_J`` by the metric ``G = J_wᵀ D J_w``, where ``J_w = ∂J/∂w`` (|S||A| × d) and
``D = diag(μ̂_E(s))`` repeated over actions: the direction is ``(G + εI)^{-1} g`` with
``ε = 1e-8·tr(G)/d``. ``J_w`` comes from ``∂Q*/∂w = Φ + γ T H_w`` with
``H_w = (I − γT^π)^{-1} E^π Φ``: one multi-right-hand-side solve with the policy's factorization.
Steps use Armijo backtracking with projection onto the box (the uniform prior of Table 2).

(The authors' ``calLogLLH_PM.m`` computes ``pinv(dPi*dPi')`` with an undefined ``dPi``; this one
runs and is tested.)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl.data import Demonstrations
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import TabularMDP, policy_iteration

__all__ = ["natpm", "NatPMResult", "policy_matching_step"]


@dataclass
class NatPMResult:
    """A NatPM run.

    Attributes:
        weight: Final weight.
        objective: Final ``f_J``.
        history: ``f_J`` after every step (the first entry is the start).
        steps: Steps taken.
        runtime: Seconds.
    """

    weight: Tensor
    objective: float
    history: list[float] = field(default_factory=list)
    steps: int = 0
    runtime: float = 0.0


def _dense_state_features(mdp: TabularMDP) -> Tensor:
    if mdp.features is None or mdp.feature_kind != "state":
        raise ArgumentError("natpm needs an MDP with state features")
    features = mdp.features
    return features.to_dense() if features.layout != torch.strided else features


def policy_matching_step(
    mdp: TabularMDP,
    demonstrations: Demonstrations,
    weight: Tensor,
    *,
    policy_beta: float = 1.0,
    policy: Tensor | None = None,
):
    """``f_J``, its gradient and the natural direction at ``weight``.

    Returns:
        (tuple[Tensor, Tensor, Tensor, Tensor]): ``(f_J, gradient, natural_direction, optimal_policy)``.
    """
    features = _dense_state_features(mdp)
    visitation = demonstrations.visitation(mdp)
    empirical = demonstrations.empirical_policy(mdp)
    solution = policy_iteration(mdp, mdp.linear_reward(weight), initial_policy=policy)
    boltzmann = torch.softmax(policy_beta * solution.q, dim=-1)  # J (S, A)
    gap = boltzmann - empirical
    objective = -float((visitation[:, None] * gap * gap).sum())
    # ∂Q*/∂w = Φ + γ T H_w with H_w = (I − γT^π)^{-1} Φ (state features: E^π Φ_SA = Φ)
    value_jacobian = solution.factorization.solve(features)  # (S, d)
    q_jacobian = features[:, None, :] + mdp.discount * mdp.expected_next(value_jacobian.t()).permute(1, 2, 0)
    mean = (boltzmann[:, :, None] * q_jacobian).sum(1, keepdim=True)
    policy_jacobian = policy_beta * boltzmann[:, :, None] * (q_jacobian - mean)  # (S, A, d)
    gradient = -2 * torch.einsum("s,sa,sad->d", visitation, gap, policy_jacobian)
    metric = torch.einsum("s,sad,sae->de", visitation, policy_jacobian, policy_jacobian)
    d = metric.shape[0]
    ridge = max(1e-8 * float(metric.diagonal().sum()) / d, 1e-12)
    direction = torch.linalg.solve(metric + ridge * torch.eye(d, dtype=metric.dtype), gradient)
    return objective, gradient, direction, solution.policy


def natpm(
    mdp: TabularMDP,
    demonstrations: Demonstrations,
    *,
    policy_beta: float = 1.0,
    steps: int = 50,
    initial_step: float = 1.0,
    bounds: tuple[float, float] | None = (-1.0, 1.0),
    initial: Tensor | None = None,
    natural: bool = True,
) -> NatPMResult:
    """Ascend ``f_J`` along the natural (or, with ``natural=False``, the plain) gradient.

    Args:
        mdp: The MDP with state features.
        demonstrations: Expert data.
        policy_beta: β_J of the Boltzmann policy.
        steps: Steps.
        initial_step: First trial step of the Armijo backtracking (halved until sufficient
            increase; grows by 2 after an accepted step).
        bounds: Projection box, or ``None``.
        initial: Starting weight (zeros by default).
        natural: Use the natural direction (NatPM) or the gradient (PlainPM).

    Returns:
        A [`NatPMResult`][].
    """
    check_int(steps, "steps")
    if not (isinstance(policy_beta, (int, float)) and math.isfinite(policy_beta) and policy_beta > 0):
        raise ArgumentError(f"policy_beta must be a finite number > 0; got {policy_beta!r}")
    start_time = time.perf_counter()
    demonstrations.check_mdp(mdp)
    weight = torch.zeros(mdp.num_features, dtype=mdp.dtype) if initial is None else initial.to(mdp.dtype).clone()
    project = (lambda w: w.clamp(bounds[0], bounds[1])) if bounds is not None else (lambda w: w)
    weight = project(weight)
    objective, gradient, direction, policy = policy_matching_step(mdp, demonstrations, weight, policy_beta=policy_beta)
    history, trial = [objective], initial_step
    for _ in range(steps):
        move = direction if natural else gradient
        accepted = False
        while trial > 1e-12:
            candidate = project(weight + trial * move)
            result = policy_matching_step(mdp, demonstrations, candidate, policy_beta=policy_beta, policy=policy)
            if result[0] >= objective + 1e-4 * float(gradient @ (candidate - weight)):
                weight, (objective, gradient, direction, policy) = candidate, result
                accepted, trial = True, trial * 2
                break
            trial /= 2
        history.append(objective)
        if not accepted:
            break
    return NatPMResult(weight, objective, history, len(history) - 1, time.perf_counter() - start_time)
