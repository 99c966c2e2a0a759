r"""Maximum margin planning (Ratliff, Bagnell & Zinkevich 2006) by projected subgradient (docs/math.md, MMP).

Minimizes ``c(w) = λ/2‖w‖² + ξ(w)^q`` with the slack
``ξ(w) = max(0, max_π (Φw + l)ᵀρ^π − wᵀμ̂_E)``, where ``l`` is the loss (zero: "MMP without the
loss function", Table 1; or Hamming: 1 on state-action pairs the expert never took) and
``μ̂_E = Φᵀρ̂_E``. The subgradient is ``λw + q ξ^{q−1}(Φᵀρ^{π̂} − μ̂_E)`` with ``π̂`` optimal for the
loss-augmented reward; steps are ``α_t = α_0/√t``. MMP with the true prior means ``λ = 1/σ²``;
without the loss it is MAP with [`ValueLikelihood`][torch_mapirl.ValueLikelihood] and a Gaussian prior.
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
from torch_mapirl.likelihoods import horizon_steps
from torch_mapirl.mdp import SolveResult, TabularMDP, policy_iteration, state_action_occupancy

__all__ = ["mmp", "MMPResult"]


@dataclass
class MMPResult:
    """An MMP run.

    Attributes:
        weight: The iterate with the lowest objective.
        objective: Its objective ``c(w)``.
        history: ``c(w_t)`` at every iterate.
        steps: Subgradient steps taken.
        solves: Loss-augmented MDP solves.
        runtime: Seconds.
    """

    weight: Tensor
    objective: float
    history: list[float] = field(default_factory=list)
    steps: int = 0
    solves: int = 0
    runtime: float = 0.0


def _check_arguments(mdp: TabularMDP, power: int, loss: str | None, lam: float, step_size: float, steps: int) -> None:
    """Validate [`mmp`][]'s arguments.

    Raises:
        ArgumentError: The MDP has no features or an argument is out of range.
    """
    if mdp.features is None:
        raise ArgumentError("mmp needs an MDP with features")
    if power not in (1, 2) or isinstance(power, bool):
        raise ArgumentError(f"power must be 1 or 2; got {power!r}")
    if loss not in (None, "hamming"):
        raise ArgumentError(f"loss must be None or 'hamming'; got {loss!r}")
    for name, value in (("lam", lam), ("step_size", step_size)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ArgumentError(f"{name} must be a finite number >= 0; got {value!r}")
    check_int(steps, "steps")


def _planned(
    mdp: TabularMDP, solution: SolveResult, augmented: Tensor, count_steps: int | None
) -> tuple[Tensor, float]:
    """The planner's ``(S, A)`` occupancy and its loss-augmented return ``(Φw + l)ᵀρ^π̂``.

    Args:
        mdp: The MDP.
        solution: Policy iteration's solution for the loss-augmented reward.
        augmented: ``(S, A)`` loss-augmented reward.
        count_steps: Horizon of the counts, or ``None`` for the infinite horizon.
    """
    if count_steps is None:
        occupancy = state_action_occupancy(mdp, solution.policy, factorization=solution.factorization)
        return occupancy, float(mdp.initial @ solution.values)
    occupancy = state_action_occupancy(mdp, solution.policy, horizon=count_steps)
    return occupancy, float((occupancy * augmented).sum())


def mmp(
    mdp: TabularMDP,
    demonstrations: Demonstrations,
    *,
    lam: float = 100.0,
    power: int = 1,
    loss: str | None = None,
    steps: int = 200,
    step_size: float = 0.001,
    bounds: tuple[float, float] | None = (-1.0, 1.0),
    initial: Tensor | None = None,
    horizon: str | int = "match_data",
) -> MMPResult:
    """Run MMP's projected subgradient method on a linear-reward MDP.

    Args:
        mdp: The MDP; must have state or state-action features Φ.
        demonstrations: Expert data (μ̂_E is discounted with the MDP's γ).
        lam: λ = 1/σ² (σ = 0.1 gives 100, the "true prior" of Table 2).
        power: Slack power q ∈ {1, 2}.
        loss: ``None`` (no loss) or ``"hamming"``.
        steps: Number of subgradient steps.
        step_size: α_0 of ``α_t = α_0/√t``.
        bounds: Box onto which w is projected, or ``None``.
        initial: Starting weight (zeros by default).
        horizon: Horizon of the planner's counts ``Φᵀρ^π̂`` and ``lᵀρ^π̂``. ``"match_data"``
            (default, as MWAL and LP-IRL) or an int: the counts of the loss-augmented optimal
            policy over that many steps, comparable with 50-step data; ``"infinite"`` is MMP
            as written, under which partition features count 100 steps against μ̂_E's
            39.5 and the subgradient is biased along 1 (with the Hamming loss on the 8×8 grid
            its policies were worse than the zero reward's). The planner stays the
            infinite-horizon optimum, so with a finite horizon the step is an approximate
            subgradient. Without the loss, w = 0 is a fixed point under either horizon.

    Returns:
        An [`MMPResult`][].
    """
    _check_arguments(mdp, power, loss, lam, step_size, steps)
    count_steps = horizon_steps(demonstrations, horizon)
    start_time = time.perf_counter()
    S, A = mdp.num_states, mdp.num_actions
    demonstrations.check_mdp(mdp)
    expert = demonstrations.feature_expectations(mdp)
    augment = torch.zeros(S, A, dtype=mdp.dtype, device=mdp.device)
    if loss == "hamming":
        augment = (demonstrations.counts(mdp) == 0).to(mdp.dtype)
    weight = torch.zeros(mdp.num_features, dtype=mdp.dtype) if initial is None else initial.to(mdp.dtype).clone()
    policy = None
    best_weight, best_objective, history = weight.clone(), math.inf, []
    for step in range(1, steps + 1):
        reward = mdp.linear_reward(weight)
        augmented = (reward[:, None] if reward.dim() == 1 else reward) + augment
        solution = policy_iteration(mdp, augmented, initial_policy=policy)
        policy = solution.policy
        occupancy, planned = _planned(mdp, solution, augmented, count_steps)
        slack = max(0.0, planned - float(weight @ expert))
        objective = 0.5 * lam * float(weight @ weight) + slack**power
        history.append(objective)
        if objective < best_objective:
            best_objective, best_weight = objective, weight.clone()
        gradient = lam * weight
        if slack > 0:
            gradient = gradient + power * slack ** (power - 1) * (mdp.feature_expectations(occupancy) - expert)
        weight = weight - step_size / math.sqrt(step) * gradient
        if bounds is not None:
            weight = weight.clamp(bounds[0], bounds[1])
    return MMPResult(best_weight, best_objective, history, steps, steps, time.perf_counter() - start_time)
