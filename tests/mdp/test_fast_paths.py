"""The solver's NumPy fast paths give the same bits as the torch code they replace."""

from __future__ import annotations

import pytest
import torch

from torch_mapirl import envs
from torch_mapirl.mdp import _csr as csr
from torch_mapirl.mdp import _policies
from torch_mapirl.mdp._linalg import PermutedFactorization, SparseLU
from torch_mapirl.mdp._policies import tie_threshold, tie_threshold_float


@pytest.fixture(scope="module")
def grid():
    return envs.gridworld_mdp(12, 1)


def test_tie_threshold_value_is_the_tie_threshold(generator):
    for _ in range(300):
        scale = 10.0 ** float(torch.randint(-6, 9, (1,), generator=generator))
        q = torch.randn(20, 4, generator=generator) * scale + torch.randn((), generator=generator) * 1e3
        assert tie_threshold_float(q) == float(tie_threshold(q))
    q32 = torch.randn(5, 3, generator=generator, dtype=torch.float32)
    assert tie_threshold_float(q32) == float(tie_threshold(q32))


def test_policy_rows_gathered_in_numpy_factor_the_same_system(grid, generator):
    ordering = _policies.shared_ordering(grid)
    permuted, order, position = ordering.permuted, ordering.order, ordering.position
    S = grid.num_states
    for _ in range(5):
        policy = torch.randint(0, grid.num_actions, (S,), generator=generator)
        rows = csr.gather_rows_csr(permuted, policy[order] * S + torch.arange(S))
        reference = PermutedFactorization(SparseLU(rows, ordering="natural"), order, position)
        fast = _policies.factorize_policy(grid, policy, validate=False)
        assert fast.ordering is ordering  # the one order of the MDP, kept on it
        for rhs in (torch.randn(S, generator=generator), torch.randn(S, 3, generator=generator)):
            for transpose in (False, True):
                slow = reference.inner.solve(rhs[order], transpose=transpose)[position]  # the torch gathers
                assert torch.equal(fast.solve(rhs, transpose=transpose), slow)
                assert torch.equal(reference.solve(rhs, transpose=transpose), slow)


def test_near_best_of_one_table_is_the_tie_threshold_rule(generator):
    for _ in range(200):
        q = torch.randn(30, 4, generator=generator) * 10.0 ** float(torch.randint(-4, 6, (1,), generator=generator))
        q[::3, 1] = q[::3, 0]  # exact ties
        q[1::3, 2] = q[1::3, 0] - 1e-14 * q.abs().max()  # ties within the threshold
        expected = q >= q.amax(-1, keepdim=True) - tie_threshold(q)
        assert torch.equal(_policies.near_best(q), expected)
