"""Every factorization backend solves plain and transposed systems like torch.linalg.solve."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl.envs import gridworld_mdp
from torch_mapirl.mdp import _policies as systems


def _system(generator, n=30):
    """A row diagonally dominant matrix like I − γT^π, with a sparse pattern."""
    weights = torch.rand(n, n, generator=generator) * (torch.rand(n, n, generator=generator) < 0.15)
    weights = weights + torch.eye(n).roll(1, 0)  # keep every row non-empty
    transition = weights / weights.sum(1, keepdim=True)
    return torch.eye(n) - 0.97 * transition


@pytest.mark.parametrize("backend", ["dense", "sparse_lu", "iterative"])
@pytest.mark.parametrize("layout", ["dense", "csr"])
def test_backends_match_dense_solve(generator, backend, layout):
    matrix = _system(generator)
    rhs = torch.randn(30, generator=generator)
    many = torch.randn(30, 4, generator=generator)
    given = matrix.to_sparse_csr() if layout == "csr" else matrix
    factorization = mi.mdp.factorize(given, backend)
    torch.testing.assert_close(factorization.solve(rhs), torch.linalg.solve(matrix, rhs))
    torch.testing.assert_close(factorization.solve(many), torch.linalg.solve(matrix, many))
    torch.testing.assert_close(factorization.solve(rhs, transpose=True), torch.linalg.solve(matrix.t(), rhs))
    torch.testing.assert_close(factorization.solve(many, transpose=True), torch.linalg.solve(matrix.t(), many))


def test_auto_picks_dense_for_dense_and_superlu_for_sparse_cpu(generator):
    matrix = _system(generator)
    assert isinstance(mi.mdp.factorize(matrix), mi.mdp.DenseLU)
    assert isinstance(mi.mdp.factorize(matrix.to_sparse_csr()), mi.mdp.SparseLU)


def test_pivoting_sparse_lu_handles_a_non_dominant_matrix(generator):
    matrix = torch.tensor([[0.0, 2.0, 0.0], [1.0, 0.0, 3.0], [0.0, 1.0, 1.0]])
    rhs = torch.tensor([1.0, 2.0, 3.0])
    lu = mi.mdp.SparseLU(matrix.to_sparse_csr(), pivot=True)
    torch.testing.assert_close(lu.solve(rhs), torch.linalg.solve(matrix, rhs))


def test_iterative_warm_start_uses_fewer_iterations(generator):
    matrix = _system(generator)
    rhs = torch.randn(30, generator=generator)
    solver = mi.mdp.IterativeSolver(matrix.to_sparse_csr())
    exact = solver.solve(rhs)
    cold = solver.last_iterations
    solver.solve(rhs, initial=exact + 1e-9)
    assert solver.last_iterations < cold


def test_iterative_warns_when_capped(generator):
    solver = mi.mdp.IterativeSolver(_system(generator).to_sparse_csr(), max_iterations=1)
    with pytest.warns(mi.errors.ConvergenceWarning, match="BiCGSTAB"):
        solver.solve(torch.randn(30, generator=generator))


def test_singular_and_bad_rhs_errors(generator):
    with pytest.raises(mi.errors.SolverError, match="exactly zero"):
        mi.mdp.DenseLU(torch.zeros(3, 3))
    with pytest.raises(mi.errors.SolverError):
        mi.mdp.SparseLU(torch.tensor([[1.0, 1.0], [1.0, 1.0]]).to_sparse_csr()).solve(torch.ones(2))
    lu = mi.mdp.factorize(_system(generator))
    with pytest.raises(mi.errors.ArgumentError, match=r"rhs must have shape \(30,\) or \(30, k\); got \(29,\)"):
        lu.solve(torch.ones(29))
    with pytest.raises(mi.errors.ArgumentError, match="backend must be one of"):
        mi.mdp.factorize(_system(generator), "cholesky")
    with pytest.raises(mi.errors.SolverError, match="zero-free diagonal"):
        mi.mdp.IterativeSolver(torch.tensor([[0.0, 1.0], [1.0, 0.0]]))


def test_shared_ordering_is_used_and_exact_for_gridworld(generator):
    mdp = gridworld_mdp(6, 2)
    policy = torch.randint(0, 4, (36,), generator=generator)
    factorization = mi.mdp.factorize_policy(mdp, policy)
    assert isinstance(factorization, mi.mdp.PermutedFactorization)
    dense = mi.mdp.policy_system(mdp, policy).to_dense()
    rhs = torch.randn(36, 2, generator=generator)
    torch.testing.assert_close(factorization.solve(rhs), torch.linalg.solve(dense, rhs))
    torch.testing.assert_close(factorization.solve(rhs, transpose=True), torch.linalg.solve(dense.t(), rhs))


def test_shared_ordering_is_skipped_when_patterns_differ(generator):
    # action 0 stays put, action 1 jumps anywhere: one policy's pattern is far from the union
    S = 12
    transitions = torch.zeros(S, 2, S)
    transitions[:, 0] = torch.eye(S)
    transitions[:, 1] = 1.0 / S
    mdp = mi.TabularMDP(transitions.to_sparse(), 0.9)
    assert systems.shared_ordering(mdp) is None
    assert isinstance(mi.mdp.factorize_policy(mdp, torch.zeros(S, dtype=torch.int64)), mi.mdp.SparseLU)


def test_policy_system_is_i_minus_gamma_t_pi(small_mdp, generator):
    policy = torch.randint(0, 3, (6,), generator=generator)
    expected = torch.eye(6) - 0.9 * small_mdp.transitions[torch.arange(6), policy]
    torch.testing.assert_close(mi.mdp.policy_system(small_mdp, policy), expected)
    sparse = mi.TabularMDP(small_mdp.transitions.to_sparse(), 0.9)
    torch.testing.assert_close(mi.mdp.policy_system(sparse, policy).to_dense(), expected)


def test_a_dense_enough_stochastic_system_of_a_sparse_mdp_is_factored_dense():
    """Mixing every action's rows fills I − γT^π: past S²/10 entries it is built and factored dense."""
    from torch_mapirl.mdp._linalg import DenseLU, SparseLU

    generator = torch.Generator().manual_seed(4)
    dense = random_mdp(12, 4, generator=generator)
    sparse = mi.TabularMDP(dense.transitions.to_sparse(), dense.discount)
    policy = torch.softmax(torch.randn(12, 4, generator=generator, dtype=torch.float64), -1)
    rhs = torch.randn(12, generator=generator, dtype=torch.float64)
    chosen = mi.mdp.factorize_policy(sparse, policy)
    assert isinstance(chosen, DenseLU)  # 12·4·12 entries ≥ 12²/10
    assert isinstance(mi.mdp.factorize_policy(sparse, policy, "sparse_lu"), SparseLU)
    reference = mi.mdp.factorize_policy(dense, policy)
    for transpose in (False, True):
        torch.testing.assert_close(
            chosen.solve(rhs, transpose=transpose), reference.solve(rhs, transpose=transpose), rtol=1e-12, atol=1e-14
        )
    sparse_grid = random_mdp(400, 2, generator=generator, sparse=True, density=0.005)
    few = torch.full((400, 2), 0.5, dtype=torch.float64)
    assert not isinstance(mi.mdp.factorize_policy(sparse_grid, few), DenseLU)  # few entries: SuperLU
