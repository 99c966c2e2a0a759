"""torch_mapirl: MAP inference for Bayesian inverse reinforcement learning (Choi & Kim, NIPS 2011).

The public API. ``torch_mapirl.envs`` (gymnasium domains) is a separate import so that the
core library does not load gymnasium::

    import torch_mapirl as mi
    from torch_mapirl import envs

    mdp = envs.gridworld_mdp(size=24, block=4)
    result = mi.policy_iteration(mdp, mdp.linear_reward(weight))
"""

from torch_mapirl import metrics
from torch_mapirl.demonstrations import Demonstrations
from torch_mapirl.errors import (
    ArgumentError,
    ConvergenceWarning,
    DemonstrationError,
    MapIRLError,
    MDPTypeError,
    MDPValidationError,
    SolverError,
)
from torch_mapirl.mdp import (
    DenseLU,
    Factorization,
    IterativeSolver,
    PermutedFactorization,
    SoftSolveResult,
    SolveResult,
    SparseLU,
    TabularMDP,
    factorize,
    factorize_policy,
    greedy_policy,
    policy_evaluation,
    policy_iteration,
    policy_system,
    q_from_values,
    soft_value_iteration,
    state_action_occupancy,
    state_occupancy,
    value_iteration,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "TabularMDP",
    "SolveResult",
    "SoftSolveResult",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "soft_value_iteration",
    "greedy_policy",
    "q_from_values",
    "policy_system",
    "factorize_policy",
    "state_occupancy",
    "state_action_occupancy",
    "Factorization",
    "DenseLU",
    "SparseLU",
    "IterativeSolver",
    "PermutedFactorization",
    "factorize",
    "Demonstrations",
    "metrics",
    "MapIRLError",
    "MDPValidationError",
    "MDPTypeError",
    "ArgumentError",
    "DemonstrationError",
    "SolverError",
    "ConvergenceWarning",
]
