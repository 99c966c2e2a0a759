"""Policy iteration's NumPy loop returns, bit for bit, what the torch loop (the reference) returns."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import envs
from torch_mapirl.mdp import center_reward, check_reward
from torch_mapirl.mdp._loops import NumpyPolicyLoop, TorchLoop, policy_loop
from torch_mapirl.qstar._adjoint import Linearization


def _problems(generator):
    yield envs.gridworld_mdp(8, 2)
    yield random_mdp(12, 4, discount=0.95, generator=generator, sparse=True)


def _rewards(mdp, generator):
    S, A = mdp.num_states, mdp.num_actions
    yield torch.randn(S, generator=generator)
    yield torch.randn(S, A, generator=generator) * 1e3 + 5.0
    tied = torch.zeros(S, A)
    tied[: S // 2] = 1.0  # every action of half the states equal: ties everywhere
    yield tied


def _same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    assert torch.equal(a, b), float((a - b).abs().max())


def test_the_loop_applies_to_sparse_float64_cpu_mdps_under_superlu_only(generator):
    grid = envs.gridworld_mdp(6, 2)
    assert isinstance(policy_loop(grid, "auto"), NumpyPolicyLoop)
    assert isinstance(policy_loop(grid, "sparse_lu"), NumpyPolicyLoop)
    assert isinstance(policy_loop(grid, "iterative"), TorchLoop)
    assert isinstance(policy_loop(grid.to(torch.float32), "auto"), TorchLoop)
    assert isinstance(policy_loop(random_mdp(6, 3, generator=generator), "auto"), TorchLoop)  # dense


def test_improve_gives_the_torch_loops_bits(generator):
    for mdp in _problems(generator):
        fast, reference = policy_loop(mdp, "auto"), TorchLoop(mdp, "auto")
        for reward in _rewards(mdp, generator):
            centered = center_reward(check_reward(mdp, reward), mdp.discount)
            start = torch.randint(0, mdp.num_actions, (mdp.num_states,), generator=generator)
            got = fast.improve(centered.reward, start, 100)
            want = reference.improve(centered.reward, start, 100)
            _same(got[0].q, want[0].q)
            _same(got[0].values, want[0].values)
            _same(got[1], want[1])
            assert got[3:] == want[3:]  # iterations, converged


def test_region_test_and_greedy_step_give_the_torch_loops_bits(generator):
    for mdp in _problems(generator):
        fast, reference = policy_loop(mdp, "auto"), TorchLoop(mdp, "auto")
        policy = torch.randint(0, mdp.num_actions, (mdp.num_states,), generator=generator)
        factorization = mi.mdp.factorize_policy(mdp, policy)
        for reward in _rewards(mdp, generator):
            checked = check_reward(mdp, reward)
            (got, violation, threshold), (want, violation_t, threshold_t) = (
                loop.test(checked, policy, factorization) for loop in (fast, reference)
            )
            _same(got.q, want.q)
            _same(got.values, want.values)
            assert (violation, threshold) == (violation_t, threshold_t)
            _same(fast.greedy(got.q, policy), reference.greedy(want.q, policy))


def test_policy_iteration_takes_the_numpy_loop_and_agrees_with_value_iteration(generator):
    mdp = envs.gridworld_mdp(10, 2)
    reward = mdp.linear_reward(envs.sample_gridworld_weights(mdp.num_features, generator))
    exact = mi.policy_iteration(mdp, reward)
    swept = mi.value_iteration(mdp, reward, rtol=1e-13)
    torch.testing.assert_close(exact.q, swept.q, rtol=0, atol=1e-9)
    assert torch.equal(exact.policy, mi.policy_iteration(mdp, reward, backend="iterative").policy)


def test_adjoint_of_one_region_equals_the_torch_adjoint(generator):
    for mdp in _problems(generator):
        policy = torch.randint(0, mdp.num_actions, (mdp.num_states,), generator=generator)
        factorization = mi.mdp.factorize_policy(mdp, policy)
        S, A = mdp.num_states, mdp.num_actions
        for state_only in (True, False):
            linearization = Linearization(
                mdp=mdp,
                policies=policy[None],
                factorizations=[factorization],
                batch=torch.Size(),
                state_only=state_only,
                reward_dtype=torch.float64,
            )
            grad_q, grad_values = torch.randn(S, A, generator=generator), torch.randn(S, generator=generator)
            for values in (None, grad_values):
                fast = linearization.adjoint(grad_q, values)
                # the torch path: two cotangents stacked take it; the first row is this one
                both = linearization.adjoint(
                    torch.stack([grad_q, grad_q]), None if values is None else torch.stack([values, values])
                )
                torch.testing.assert_close(fast, both[0], rtol=1e-14, atol=1e-14)


def test_a_non_finite_solve_in_the_loop_is_the_solvers_error(generator):
    mdp = envs.gridworld_mdp(4, 2)
    loop = policy_loop(mdp, "auto").loop
    policy = torch.zeros(mdp.num_states, dtype=torch.int64).numpy()
    reward = torch.zeros(mdp.num_states, dtype=torch.float64)
    reward[3] = float("nan")
    with pytest.raises(mi.errors.SolverError, match="sparse LU solve produced non-finite values"):
        loop.evaluate(reward.numpy(), policy, loop.ordering.factorize(policy))
