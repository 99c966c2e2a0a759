"""The exact and soft MDP solvers behind one import.

Every solver accepts a reward ``(..., S)`` (state-only, ``R(s, a) = r(s)``) or ``(..., S, A)``
with any leading batch dims, dense or sparse MDPs, float32/float64 and any device. Each family
lives in its own module: [`policy_iteration`][torch_mapirl.mdp.policy_iteration],
[`value_iteration`][torch_mapirl.mdp.value_iteration], [`evaluation`][torch_mapirl.mdp.evaluation] (policy
evaluation and ``Q`` from values) and [`soft`][torch_mapirl.mdp.soft] (soft value iteration);
greedy policies and their tie-breaking are in [`greedy`][torch_mapirl.mdp.greedy].
"""

from torch_mapirl.mdp.evaluation import policy_evaluation, q_from_values
from torch_mapirl.mdp.greedy import greedy_policy, near_best
from torch_mapirl.mdp.policy_iteration import policy_iteration
from torch_mapirl.mdp.results import SoftSolveResult, SolveResult
from torch_mapirl.mdp.soft import soft_value_iteration
from torch_mapirl.mdp.value_iteration import value_iteration

__all__ = [
    "SolveResult",
    "SoftSolveResult",
    "value_iteration",
    "policy_iteration",
    "policy_evaluation",
    "soft_value_iteration",
    "greedy_policy",
    "near_best",
    "q_from_values",
]
