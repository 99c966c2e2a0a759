r"""LP-IRL from sampled trajectories (Ng & Russell 2000, §5; docs/math.md, LP-IRL).

Start from a random policy π₁. At iteration k solve the linear program

.. math::

    \max_{|w_j| \le 1} \sum_{i \le k} p\big(\hat V^E(w) - V^{\pi_i}(\alpha; w)\big),
    \qquad p(x) = \min(x, 2x),

where ``V̂^E(w) = wᵀμ̂_E`` is the expert's empirical discounted feature count and
``V^{π_i}(α; w) = wᵀμ^{π_i}`` is exact from the model; then add ``π_{k+1} = π*(Φw)``. The
concave piecewise-linear objective becomes an LP with one epigraph variable per policy:
``max Σ t_i`` s.t. ``t_i ≤ c_iᵀw``, ``t_i ≤ 2c_iᵀw``, ``c_i = μ̂_E − μ^{π_i}``.

The LP is solved by SciPy's HiGHS (``scipy.optimize.linprog``): an LP needs a simplex or
interior-point solver, torch has none, and writing one by hand would be worse than the
well-kept one already installed with our SciPy dependency (the one use of SciPy outside
the sparse LU of `_linalg`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from torch_mapirl._arguments import as_generator, check_int
from torch_mapirl.data import Demonstrations
from torch_mapirl.errors import ArgumentError, SolverError
from torch_mapirl.likelihoods import horizon_steps
from torch_mapirl.mdp import TabularMDP, policy_iteration, state_action_occupancy

__all__ = ["lp_irl", "LPIRLResult"]


@dataclass
class LPIRLResult:
    """An LP-IRL run.

    Attributes:
        weight: The weight of the last LP.
        objective: Its LP objective ``Σ_i p(cᵢᵀw)``.
        policies: ``(k, S)`` the policies π₁ … π_k the LP compared against.
        history: LP objective after every iteration.
        iterations: LPs solved.
        runtime: Seconds.
    """

    weight: Tensor
    objective: float
    policies: Tensor
    history: list[float] = field(default_factory=list)
    iterations: int = 0
    runtime: float = 0.0


def _solve_lp(gaps: np.ndarray, bound: float) -> tuple[np.ndarray, float]:
    """``max Σ_i min(cᵢᵀw, 2cᵢᵀw)`` over ``|w| ≤ bound``; rows of ``gaps`` are the cᵢ."""
    from scipy.optimize import linprog

    k, d = gaps.shape
    # variables [w (d), t (k)]; minimize −Σ t
    cost = np.concatenate([np.zeros(d), -np.ones(k)])
    eye = np.eye(k)
    upper = np.vstack([np.hstack([-gaps, eye]), np.hstack([-2.0 * gaps, eye])])
    bounds = [(-bound, bound)] * d + [(None, None)] * k
    solution = linprog(cost, A_ub=upper, b_ub=np.zeros(2 * k), bounds=bounds, method="highs")
    if solution.status != 0:
        raise SolverError(f"LP-IRL's linear program failed: {solution.message}")
    return solution.x[:d], -float(solution.fun)


def lp_irl(
    mdp: TabularMDP,
    demonstrations: Demonstrations,
    *,
    iterations: int = 20,
    bound: float = 1.0,
    generator: torch.Generator | int = 0,
    horizon: str | int = "match_data",
) -> LPIRLResult:
    """Run LP-IRL from sampled trajectories.

    Args:
        mdp: The MDP with (state or state-action) features Φ.
        demonstrations: Expert data; μ̂_E is their discounted feature count.
        iterations: Number of LPs K (policies added after the random first one).
        bound: The box ``|w_j| ≤ bound``.
        generator: Source of the random first policy (an int seeds a new generator).
        horizon: Horizon of the policies' feature counts μ^{π_i}. ``"match_data"`` (default)
            uses the data's trajectory length, so that μ^{π_i} and μ̂_E count the same number
            of discounted steps; ``"infinite"`` is the literal reading of the method, under which
            partition features give ``Σμ^π = 1/(1−γ) = 100`` against the 50-step data's 39.5 and
            the LP is pushed to ``w = −1`` (measured on the 8×8 grid: V gap 8.7); or an int.

    Returns:
        An [`LPIRLResult`][].

    Raises:
        ArgumentError: No features or a bad argument.
        SolverError: The LP solver failed.
    """
    if mdp.features is None:
        raise ArgumentError("lp_irl needs an MDP with features")
    check_int(iterations, "iterations")
    if not (isinstance(bound, (int, float)) and math.isfinite(bound) and bound > 0):
        raise ArgumentError(f"bound must be a finite number > 0; got {bound!r}")
    generator = as_generator(generator)
    steps = horizon_steps(demonstrations, horizon)
    demonstrations.check_mdp(mdp)
    start_time = time.perf_counter()
    expert = demonstrations.feature_expectations(mdp)
    policy = torch.randint(0, mdp.num_actions, (mdp.num_states,), generator=generator)
    policies, gaps, history = [policy], [], []
    weight, objective = torch.zeros(mdp.num_features, dtype=mdp.dtype), 0.0
    for _ in range(iterations):
        occupancy = state_action_occupancy(mdp, policies[-1], horizon=steps)
        gaps.append((expert - mdp.feature_expectations(occupancy)).cpu().numpy())
        found, objective = _solve_lp(np.stack(gaps), float(bound))
        weight = torch.as_tensor(found, dtype=mdp.dtype)
        history.append(objective)
        policies.append(policy_iteration(mdp, mdp.linear_reward(weight), initial_policy=policies[-1]).policy)
    return LPIRLResult(
        weight, objective, torch.stack(policies[:-1]), history, iterations, time.perf_counter() - start_time
    )
