"""Tabular MDPs and their exact solvers (layer 0: imports only torch, numpy and, in linalg, scipy).

The public seam other rooms build on: [`TabularMDP`][]; the solvers; policy evaluation with
a given factorization ([`evaluate_policy`][]) and action values from values
([`q_values`][]); the checked-reward value ([`check_reward`][]); greedy policies with the
shared tie-breaking; the action-major reward layout; and the factorizations of ``I − γT^π``.
"""

from torch_mapirl.mdp.centering import CenteredReward, center_reward, split_offset, without_offset
from torch_mapirl.mdp.checks import CheckedReward, check_policy, check_reward, tie_tolerance
from torch_mapirl.mdp.columns import reward_columns
from torch_mapirl.mdp.evaluation import (
    PolicyValues,
    evaluate_policy,
    policy_evaluation,
    policy_reward,
    q_from_values,
    q_values,
)
from torch_mapirl.mdp.greedy import greedy_policy, near_best, tie_threshold
from torch_mapirl.mdp.linalg import (
    DenseLU,
    Factorization,
    IterativeSolver,
    PermutedFactorization,
    SparseLU,
    factorize,
)
from torch_mapirl.mdp.occupancy import state_action_occupancy, state_occupancy
from torch_mapirl.mdp.policy_iteration import policy_iteration
from torch_mapirl.mdp.results import SoftSolveResult, SolveResult
from torch_mapirl.mdp.soft import soft_backups, soft_value_iteration
from torch_mapirl.mdp.systems import factorize_policy, policy_system
from torch_mapirl.mdp.tabular import TabularMDP
from torch_mapirl.mdp.value_iteration import value_iteration

__all__ = [
    "TabularMDP",
    "SolveResult",
    "SoftSolveResult",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "soft_value_iteration",
    "soft_backups",
    "greedy_policy",
    "near_best",
    "q_from_values",
    "q_values",
    "evaluate_policy",
    "PolicyValues",
    "policy_reward",
    "reward_columns",
    "CheckedReward",
    "check_reward",
    "check_policy",
    "tie_tolerance",
    "tie_threshold",
    "CenteredReward",
    "center_reward",
    "without_offset",
    "split_offset",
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
