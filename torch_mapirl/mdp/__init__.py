"""Tabular MDPs and their exact solvers (layer 0: imports only torch, numpy and, in linalg, scipy).

[`TabularMDP`][torch_mapirl.mdp.TabularMDP] holds ``⟨S, A, T, γ, α⟩`` (dense or sparse ``T``,
dense or CSR features), validated once. The solvers take a reward ``(..., S)`` or
``(..., S, A)`` with any leading batch dims: [`policy_iteration`][torch_mapirl.mdp.policy_iteration]
and [`value_iteration`][torch_mapirl.mdp.value_iteration] (returning a
[`SolveResult`][torch_mapirl.mdp.SolveResult]), [`soft_value_iteration`][torch_mapirl.mdp.soft_value_iteration],
[`policy_evaluation`][torch_mapirl.mdp.policy_evaluation] of a fixed policy,
[`q_from_values`][torch_mapirl.mdp.q_from_values], [`greedy_policy`][torch_mapirl.mdp.greedy_policy]
with the shared tie-breaking, and the discounted occupancies. The linear systems ``I − γT^π`` are
factorized by [`factorize`][torch_mapirl.mdp.factorize] with a backend of your choice
([`SparseLU`][torch_mapirl.mdp.SparseLU], [`DenseLU`][torch_mapirl.mdp.DenseLU],
[`IterativeSolver`][torch_mapirl.mdp.IterativeSolver]).

The other names importable here (the checked reward, the centring, the policy systems, the CSR
product) are seams between the library's rooms, not public API.
"""

from torch_mapirl.mdp import _csr as csr  # noqa: F401  (a seam: the CSR feature product)
from torch_mapirl.mdp._checks import (
    CenteredReward,
    CheckedReward,
    center_reward,
    check_policy,
    check_reward,
    reward_columns,
    split_offset,
    tie_rtol,
    without_offset,
)
from torch_mapirl.mdp._linalg import (
    BACKENDS,
    DenseLU,
    Factorization,
    IterativeSolver,
    PermutedFactorization,
    SharedOrdering,
    SparseLU,
    factorize,
)
from torch_mapirl.mdp._loops import numpy_loop_for, policy_loop
from torch_mapirl.mdp._occupancy import (
    forward_visitation,
    state_action_occupancy,
    state_occupancy,
)
from torch_mapirl.mdp._policies import (
    PolicyValues,
    factored_policy_values,
    factorize_policy,
    greedy_policy,
    near_best,
    policy_evaluation,
    policy_reward,
    policy_system,
    q_from_values,
    q_of_checked,
    tie_threshold,
    tie_threshold_float,
)
from torch_mapirl.mdp._soft import (
    soft_backups,
    soft_newton_fixed_point,
    soft_value_iteration,
)
from torch_mapirl.mdp._solvers import (
    SWEEP_RTOL,
    SoftSolveResult,
    SolveResult,
    improve_policy,
    policy_iteration,
    value_iteration,
)
from torch_mapirl.mdp._tabular import TabularMDP
from torch_mapirl.mdp._validation import check_initial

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
    "state_occupancy",
    "state_action_occupancy",
    "factorize_policy",
    "factorize",
    "Factorization",
    "SparseLU",
    "DenseLU",
    "IterativeSolver",
]
