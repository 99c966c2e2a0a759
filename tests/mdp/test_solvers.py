"""Solvers agree with each other and with the Bellman equations, on dense and sparse MDPs."""

from __future__ import annotations

import warnings

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_mapirl as mi
from tests.helpers import random_mdp


def _assert_bellman_optimal(mdp, reward, result, atol=1e-8):
    """Q = R + γTV, V = max_a Q and the policy attains the max."""
    q = mi.mdp.q_from_values(mdp, reward, result.values)
    torch.testing.assert_close(result.q, q, atol=atol, rtol=0)
    # policy iteration keeps its current action within the tie threshold (1e-9 of Q's spread),
    # so V^π may sit that far below max_a Q
    ties = max(atol, float(mi.mdp.tie_threshold(q)))
    torch.testing.assert_close(result.values, q.amax(-1), atol=ties, rtol=0)
    chosen = q.gather(-1, result.policy[..., None]).squeeze(-1)
    torch.testing.assert_close(chosen, q.amax(-1), atol=ties, rtol=0)


@settings(max_examples=40, deadline=None)
@given(
    num_states=st.integers(1, 9),
    num_actions=st.integers(1, 4),
    discount=st.floats(0.0, 0.97),
    density=st.floats(0.2, 1.0),
    seed=st.integers(0, 2**31 - 1),
    state_only=st.booleans(),
    sparse=st.booleans(),
)
def test_value_and_policy_iteration_agree_on_random_mdps(
    num_states, num_actions, discount, density, seed, state_only, sparse
):
    generator = torch.Generator().manual_seed(seed)
    mdp = random_mdp(num_states, num_actions, discount=discount, generator=generator, sparse=sparse, density=density)
    shape = (num_states,) if state_only else (num_states, num_actions)
    reward = torch.randn(shape, generator=generator)
    vi = mi.mdp.value_iteration(mdp, reward)
    pi = mi.mdp.policy_iteration(mdp, reward)
    assert vi.converged and pi.converged
    torch.testing.assert_close(vi.values, pi.values, atol=1e-8, rtol=0)
    torch.testing.assert_close(vi.q, pi.q, atol=1e-8, rtol=0)
    _assert_bellman_optimal(mdp, reward, pi, atol=1e-10)
    evaluated = mi.mdp.policy_evaluation(mdp, reward, pi.policy)
    torch.testing.assert_close(evaluated, pi.values, atol=1e-10, rtol=0)
    # the value-iteration policy is optimal too: evaluating it gives V*
    torch.testing.assert_close(mi.mdp.policy_evaluation(mdp, reward, vi.policy), pi.values, atol=1e-7, rtol=0)


def test_policy_evaluation_against_dense_inverse(small_mdp, generator):
    reward = torch.randn(6, 3, generator=generator)
    policy = torch.randint(0, 3, (6,), generator=generator)
    T_pi = small_mdp.transitions[torch.arange(6), policy]
    r_pi = reward[torch.arange(6), policy]
    expected = torch.linalg.solve(torch.eye(6) - 0.9 * T_pi, r_pi)
    for backend in ("auto", "dense", "sparse_lu", "iterative"):
        torch.testing.assert_close(mi.mdp.policy_evaluation(small_mdp, reward, policy, backend=backend), expected)


def test_stochastic_policy_evaluation(small_mdp, generator):
    reward = torch.randn(6, 3, generator=generator)
    policy = torch.softmax(torch.randn(6, 3, generator=generator), -1)
    T_pi = torch.einsum("sa,sat->st", policy, small_mdp.transitions)
    expected = torch.linalg.solve(torch.eye(6) - 0.9 * T_pi, (policy * reward).sum(-1))
    torch.testing.assert_close(mi.mdp.policy_evaluation(small_mdp, reward, policy), expected)
    sparse = mi.TabularMDP(small_mdp.transitions.to_sparse(), 0.9, small_mdp.initial)
    torch.testing.assert_close(mi.mdp.policy_evaluation(sparse, reward, policy), expected)


def test_batched_rewards_match_one_at_a_time(generator):
    mdp = random_mdp(7, 3, discount=0.95, generator=generator, sparse=True, density=0.5)
    rewards = torch.randn(2, 3, 7, generator=generator)
    for solver in (mi.mdp.value_iteration, mi.mdp.policy_iteration):
        batch = solver(mdp, rewards)
        assert batch.q.shape == (2, 3, 7, 3) and batch.policy.shape == (2, 3, 7)
        for i in range(2):
            for j in range(3):
                single = solver(mdp, rewards[i, j])
                torch.testing.assert_close(batch.values[i, j], single.values)
                assert torch.equal(batch.policy[i, j], single.policy)
    assert len(mi.mdp.policy_iteration(mdp, rewards).factorizations) == 6
    policies = mi.mdp.policy_iteration(mdp, rewards).policy
    values = mi.mdp.policy_evaluation(mdp, rewards, policies)
    torch.testing.assert_close(values, mi.mdp.policy_iteration(mdp, rewards).values)


def test_state_reward_equals_broadcast_state_action_reward(small_mdp, generator):
    reward = torch.randn(6, generator=generator)
    a = mi.mdp.policy_iteration(small_mdp, reward)
    b = mi.mdp.policy_iteration(small_mdp, reward[:, None].expand(6, 3))
    torch.testing.assert_close(a.q, b.q)
    assert torch.equal(a.policy, b.policy)


def test_warm_start_converges_in_one_step_and_agrees(generator):
    mdp = random_mdp(8, 3, discount=0.99, generator=generator, sparse=True)
    reward = torch.randn(8, 3, generator=generator)
    cold = mi.mdp.policy_iteration(mdp, reward)
    warm = mi.mdp.policy_iteration(mdp, reward * 1.001, initial_policy=cold.policy)
    assert warm.iterations == 1 and torch.equal(warm.policy, cold.policy)
    torch.testing.assert_close(warm.values, cold.values * 1.001)


def test_ties_break_to_current_then_lowest_index():
    q = torch.tensor([[1.0, 1.0, 0.0], [0.0, 2.0, 2.0 + 1e-12], [3.0, 1.0, 3.0]])
    assert mi.mdp.greedy_policy(q).tolist() == [0, 1, 0]
    assert mi.mdp.greedy_policy(q, current=torch.tensor([1, 2, 1])).tolist() == [1, 2, 0]


def test_policy_iteration_is_deterministic_on_a_fully_tied_reward():
    mdp = random_mdp(5, 3, discount=0.9)
    result = mi.mdp.policy_iteration(mdp, torch.ones(5))
    assert result.policy.tolist() == [0] * 5
    assert result.iterations == 1


def test_float32_agrees_with_float64(generator):
    mdp = random_mdp(6, 3, discount=0.95, generator=generator, sparse=True, density=0.7)
    reward = torch.randn(6, 3, generator=generator)
    exact = mi.mdp.policy_iteration(mdp, reward)
    single = mdp.to(dtype=torch.float32)
    for solver in (mi.mdp.value_iteration, mi.mdp.policy_iteration):
        result = solver(single, reward.float())
        assert result.values.dtype == torch.float32
        # value iteration stops at a sweep change of 1e-6·‖V‖, i.e. within γ/(1−γ)·1e-6·‖V‖
        torch.testing.assert_close(result.values.double(), exact.values, atol=1e-4, rtol=1e-4)


def test_value_iteration_warns_at_the_cap(small_mdp):
    with pytest.warns(mi.errors.ConvergenceWarning, match="max_iterations=3"):
        result = mi.mdp.value_iteration(small_mdp, torch.arange(6.0), max_iterations=3)
    assert not result.converged and result.iterations == 3


def test_value_iteration_initial_values(small_mdp, generator):
    reward = torch.randn(6, generator=generator)
    exact = mi.mdp.policy_iteration(small_mdp, reward)
    started = mi.mdp.value_iteration(small_mdp, reward, initial_values=exact.values)
    assert started.iterations <= 8  # one convergence check
    torch.testing.assert_close(started.values, exact.values)


def test_solve_result_factorization_accessor(small_mdp):
    result = mi.mdp.policy_iteration(small_mdp, torch.ones(6))
    assert isinstance(result.factorization, mi.mdp.Factorization)
    with pytest.raises(mi.errors.ArgumentError, match="holds 0 factorizations"):
        _ = mi.mdp.value_iteration(small_mdp, torch.ones(6)).factorization


# ------------------------------------------------------------------------------ soft VI
def test_soft_newton_and_sweeps_agree_and_satisfy_soft_bellman(generator):
    for sparse in (False, True):
        mdp = random_mdp(7, 3, discount=0.95, generator=generator, sparse=sparse, density=0.6)
        reward = 3 * torch.randn(2, 7, 3, generator=generator)
        newton = mi.mdp.soft_value_iteration(mdp, reward)
        sweeps = mi.mdp.soft_value_iteration(mdp, reward, method="iteration")
        assert newton.converged and sweeps.converged and newton.iterations < 15
        # sweeps stop at a change of 1e-12·‖V‖, i.e. within γ/(1−γ)·1e-12·‖V‖ ≈ 2e-9 here
        torch.testing.assert_close(newton.values, sweeps.values, atol=1e-8, rtol=0)
        q = reward + 0.95 * mdp.expected_next(newton.values)
        torch.testing.assert_close(newton.q, q)
        torch.testing.assert_close(newton.values, torch.logsumexp(q, -1))
        torch.testing.assert_close(newton.log_policy.exp().sum(-1), torch.ones(2, 7))


def test_soft_temperature_limits_to_hard_max(small_mdp, generator):
    reward = torch.randn(6, 3, generator=generator)
    hard = mi.mdp.policy_iteration(small_mdp, reward).values
    soft = mi.mdp.soft_value_iteration(small_mdp, reward, temperature=1e-4).values
    torch.testing.assert_close(soft, hard, atol=1e-2, rtol=0)
    assert bool((soft >= hard - 1e-9).all())  # logsumexp upper-bounds the max


def test_soft_is_stable_for_large_rewards(small_mdp):
    reward = torch.full((6, 3), -800.0)
    reward[:, 0] = 900.0
    result = mi.mdp.soft_value_iteration(small_mdp, reward)
    assert torch.isfinite(result.values).all() and torch.isfinite(result.log_policy).all()


def test_soft_finite_horizon_recursion(small_mdp, generator):
    reward = torch.randn(6, 3, generator=generator)
    result = mi.mdp.soft_value_iteration(small_mdp, reward, horizon=4)
    assert result.q.shape == (4, 6, 3) and result.values.shape == (4, 6)
    next_values = torch.zeros(6)
    for t in reversed(range(4)):
        q = reward + 0.9 * small_mdp.expected_next(next_values)
        torch.testing.assert_close(result.q[t], q)
        next_values = torch.logsumexp(q, -1)
        torch.testing.assert_close(result.values[t], next_values)
    undiscounted = mi.mdp.soft_value_iteration(small_mdp, reward, horizon=1, discount=1.0)
    torch.testing.assert_close(undiscounted.values[0], torch.logsumexp(reward, -1))


def test_soft_argument_errors(small_mdp):
    with pytest.raises(mi.errors.ArgumentError, match="temperature must be > 0"):
        mi.mdp.soft_value_iteration(small_mdp, torch.ones(6), temperature=0.0)
    with pytest.raises(mi.errors.ArgumentError, match="horizon must be an int >= 1 or None"):
        mi.mdp.soft_value_iteration(small_mdp, torch.ones(6), horizon=0)
    with pytest.raises(mi.errors.ArgumentError, match="method must be"):
        mi.mdp.soft_value_iteration(small_mdp, torch.ones(6), method="magic")
    with pytest.raises(mi.errors.ArgumentError, match=r"\[0, 1\) for the infinite horizon"):
        mi.mdp.soft_value_iteration(small_mdp, torch.ones(6), discount=1.0)


# ------------------------------------------------------------------------------ bad input
def test_reward_and_policy_errors(small_mdp):
    message = r"reward must have shape \(\.\.\., 6\) or \(\.\.\., 6, 3\) for this MDP; got \(5,\)"
    with pytest.raises(mi.errors.ArgumentError, match=message):
        mi.mdp.policy_iteration(small_mdp, torch.ones(5))
    with pytest.raises(mi.errors.MDPTypeError, match="reward must be a floating tensor; got torch.int64"):
        mi.mdp.value_iteration(small_mdp, torch.ones(6, dtype=torch.int64))
    with pytest.raises(mi.errors.ArgumentError, match=r"policy\[4\] = 3 is not an action in \[0, 3\)"):
        mi.mdp.policy_evaluation(small_mdp, torch.ones(6), torch.tensor([0, 1, 2, 0, 3, 0]))
    with pytest.raises(
        mi.errors.ArgumentError, match=r"deterministic policy must have shape \(\.\.\., 6\); got \(4,\)"
    ):
        mi.mdp.policy_evaluation(small_mdp, torch.ones(6), torch.zeros(4, dtype=torch.int64))
    bad = torch.full((6, 3), 0.4)
    with pytest.raises(mi.errors.ArgumentError, match=r"policy\[0, :\] sums to 1.2, expected 1"):
        mi.mdp.policy_evaluation(small_mdp, torch.ones(6), bad)
    with pytest.raises(mi.errors.ArgumentError, match="initial_policy must be deterministic"):
        mi.mdp.policy_iteration(small_mdp, torch.ones(6), initial_policy=torch.full((6, 3), 1 / 3))
    with pytest.raises(mi.errors.ArgumentError, match=r"values must have shape \(\.\.\., 6\)"):
        mi.mdp.q_from_values(small_mdp, torch.ones(6), torch.ones(5))


def test_no_warnings_on_normal_use(small_mdp):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mi.mdp.policy_iteration(small_mdp.to(dtype=torch.float64), torch.ones(6))
