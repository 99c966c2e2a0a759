"""Tabular MDPs and their exact solvers (layer 0: imports only torch, numpy and, in linalg, scipy)."""

from torch_mapirl.mdp.linalg import (
    DenseLU,
    Factorization,
    IterativeSolver,
    PermutedFactorization,
    SparseLU,
    factorize,
)
from torch_mapirl.mdp.occupancy import state_action_occupancy, state_occupancy
from torch_mapirl.mdp.solvers import (
    SoftSolveResult,
    SolveResult,
    greedy_policy,
    policy_evaluation,
    policy_iteration,
    q_from_values,
    soft_value_iteration,
    value_iteration,
)
from torch_mapirl.mdp.systems import factorize_policy, policy_system
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = [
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
]
