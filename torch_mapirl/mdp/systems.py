r"""The policy-evaluation system ``I − γT^π`` and its factorization.

Policy iteration, the adjoint of Theorem 3 and the occupancy measure all solve with
``I − γT^π``. For sparse MDPs on the CPU this module reuses one fill-reducing ordering across
policies whenever the pattern of a single policy's system is (nearly) the pattern of all
actions together — true of the gridworld, whose slip reaches every neighbour under every
action. The system is then gathered row by row from a pre-permuted copy of the MDP's system
rows, and SuperLU factors it in natural order; on the 24×24 gridworld this cuts the
factorization by ~30% and removes every per-policy permutation.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.mdp import csr
from torch_mapirl.mdp.checks import check_policy
from torch_mapirl.mdp.linalg import DenseLU, Factorization, PermutedFactorization, SparseLU, factorize
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = ["policy_system", "factorize_policy"]

# Reuse the all-actions ordering when its pattern has at most this many times the non-zeros
# of one policy's system; beyond that the per-policy minimum-degree ordering is kept.
_SHARED_PATTERN_RATIO = 1.25
_PLAN_KEY = "sparse_lu_plan"
# A stochastic policy's system with more than S²/10 entries is built and factored dense.
_DENSE_FILL_DIVISOR = 10


def policy_system(mdp: TabularMDP, policy: Tensor, *, validate: bool = True) -> Tensor:
    r"""The matrix ``I − γT^π`` (dense, or CSR for a sparse MDP) of policy evaluation.

    Args:
        mdp: The MDP.
        policy: Deterministic ``(S,)`` or stochastic ``(S, A)`` policy.
        validate: Check ``policy`` first; solvers that validated it already pass ``False``
            (deterministic policies must then be int64 on the MDP's device).

    Returns:
        ``(S, S)`` dense or CSR matrix.
    """
    if validate:
        policy, _ = check_policy(mdp, policy)
    return _policy_system(mdp, policy)


def _policy_system(mdp: TabularMDP, policy: Tensor) -> Tensor:
    S, gamma = mdp.num_states, mdp.discount
    if not mdp.is_sparse:
        system = mdp.policy_matrix(policy).mul_(-gamma)
        system.diagonal().add_(1.0)
        return system
    if policy.dtype == torch.int64:
        return csr.gather_rows_csr(mdp.system_rows, policy * S + torch.arange(S, device=mdp.device))
    rows, cols, vals = mdp.policy_entries(policy)
    diagonal = torch.arange(S, device=mdp.device)
    return csr.csr_from_coo(
        torch.cat([rows, diagonal]),
        torch.cat([cols, diagonal]),
        torch.cat([vals * -gamma, torch.ones(S, dtype=mdp.dtype, device=mdp.device)]),
        (S, S),
    )


def factorize_policy(mdp: TabularMDP, policy: Tensor, backend: str = "auto", *, validate: bool = True) -> Factorization:
    r"""Factor ``I − γT^π`` for exact evaluation and adjoint solves.

    Args:
        mdp: The MDP.
        policy: Deterministic ``(S,)`` or stochastic ``(S, A)`` policy.
        backend: See [`torch_mapirl.mdp.linalg.factorize`][].
        validate: Check ``policy`` first; solvers that validated it already pass ``False``
            (deterministic policies must then be int64 on the MDP's device).

    Returns:
        A [`Factorization`][torch_mapirl.mdp.linalg.Factorization] that can be cached and reused.
    """
    mdp.require_discounted("factorize_policy (I − γT^π is singular at γ = 1)")
    if validate:
        policy, _ = check_policy(mdp, policy)
    if not mdp.is_sparse:
        system = _policy_system(mdp, policy)
        return DenseLU(system) if backend in ("auto", "dense") else factorize(system, backend)
    if policy.dtype != torch.int64 and backend in ("auto", "dense"):
        dense = _dense_stochastic_system(mdp, policy, force=backend == "dense")
        if dense is not None:
            return DenseLU(dense)
    on_cpu_lu = backend == "sparse_lu" or (backend == "auto" and mdp.device.type == "cpu")
    if on_cpu_lu and policy.dtype == torch.int64:
        plan = _shared_ordering(mdp)
        if plan is not None:
            permuted_rows, order, position = plan
            S = mdp.num_states
            rows = policy[order] * S + torch.arange(S, device=mdp.device)
            inner = SparseLU(csr.gather_rows_csr(permuted_rows, rows), ordering="natural")
            return PermutedFactorization(inner, order, position)
    return factorize(_policy_system(mdp, policy), backend)


def _dense_stochastic_system(mdp: TabularMDP, policy: Tensor, *, force: bool) -> Tensor | None:
    r"""``I − γT^π`` of a stochastic policy on a sparse MDP as a dense matrix, when that is the cheaper form.

    Mixing every action's rows makes ``T^π`` far denser than ``T``: when its entries reach a
    tenth of ``S²`` (``force``: always) it is accumulated straight into a dense matrix, which
    skips the sort of a CSR build and lets a dense LU (faster than SuperLU at that fill) factor it.
    """
    S = mdp.num_states
    rows, cols, values = mdp.policy_entries(policy)
    if not force and rows.numel() * _DENSE_FILL_DIVISOR < S * S:
        return None
    system = torch.zeros(S, S, dtype=mdp.dtype, device=mdp.device)
    system.index_put_((rows, cols), values * -mdp.discount, accumulate=True)
    system.diagonal().add_(1.0)
    return system


def _shared_ordering(mdp: TabularMDP) -> tuple[Tensor, Tensor, Tensor] | None:
    """The reusable ordering of a sparse MDP, computed once and kept in ``mdp.cache``.

    Returns:
        ``(permuted_system_rows, order, position)`` or ``None`` when policies' patterns differ
        too much for one ordering to serve them all.
    """
    if _PLAN_KEY in mdp.cache:
        return mdp.cache[_PLAN_KEY]
    S, A = mdp.num_states, mdp.num_actions
    uniform = torch.full((S, A), 1.0 / A, dtype=mdp.dtype, device=mdp.device)
    union = _policy_system(mdp, uniform)  # pattern of all actions together
    single = _policy_system(mdp, torch.zeros(S, dtype=torch.int64, device=mdp.device))
    plan = None
    if union.values().numel() <= _SHARED_PATTERN_RATIO * single.values().numel():
        permutation = torch.from_numpy(SparseLU(union).column_permutation.copy()).to(torch.int64)
        order = torch.argsort(permutation)
        position = torch.argsort(order)
        # Row a·S + i of the permuted rows is system row a·S + order[i], columns relabelled.
        source = csr.gather_rows_csr(mdp.system_rows, (torch.arange(A)[:, None] * S + order).reshape(-1))
        permuted = csr.csr_from_coo(
            csr.row_indices(source),
            position[source.col_indices().to(torch.int64)],
            source.values(),
            (A * S, S),
        )
        plan = (permuted, order, position)
    mdp.cache[_PLAN_KEY] = plan
    return plan
