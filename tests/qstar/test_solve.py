"""OptimalQ: adjoint gradients, agreement with unrolled value iteration, and the region cache."""

from __future__ import annotations

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl import envs


def _mdps(generator):
    dense = random_mdp(6, 3, discount=0.9, generator=generator, density=0.6)
    sparse = mi.TabularMDP(dense.transitions.to_sparse(), 0.9, dense.initial)
    return {"dense": dense, "sparse": sparse}


@pytest.mark.parametrize("layout", ["dense", "sparse"])
@pytest.mark.parametrize("shape", [(6,), (6, 3), (2, 6), (2, 6, 3)])
def test_gradcheck(generator, layout, shape):
    mdp = _mdps(generator)[layout]
    reward = torch.randn(shape, generator=generator, requires_grad=True)
    module = mi.OptimalQ(mdp)
    assert torch.autograd.gradcheck(lambda r: module(r, return_values=True), (reward,))
    assert torch.autograd.gradcheck(lambda r: module(r), (reward,))


def _unrolled_q(mdp, reward, sweeps=400):
    """Q* by plain differentiable value iteration (a second implementation)."""
    T = mdp.dense_transitions()
    sa = reward[:, None].expand(-1, mdp.num_actions) if reward.dim() == 1 else reward
    values = torch.zeros(mdp.num_states, dtype=reward.dtype)
    for _ in range(sweeps):
        q = sa + mdp.discount * torch.einsum("sat,t->sa", T, values)
        values = q.max(-1).values
    return q


@pytest.mark.parametrize("state_only", [True, False])
def test_matches_autograd_through_unrolled_value_iteration(generator, state_only):
    mdp = _mdps(generator)["sparse"]
    shape = (6,) if state_only else (6, 3)
    reward = torch.randn(shape, generator=generator, requires_grad=True)
    weights = torch.randn(6, 3, generator=generator)
    q = mi.OptimalQ(mdp)(reward)
    (grad,) = torch.autograd.grad((weights * q).sum(), reward)
    q_ref = _unrolled_q(mdp, reward)
    (grad_ref,) = torch.autograd.grad((weights * q_ref).sum(), reward)
    torch.testing.assert_close(q, q_ref, atol=1e-9, rtol=0)
    torch.testing.assert_close(grad, grad_ref, atol=1e-8, rtol=0)


def test_value_output_is_the_optimal_value(generator):
    mdp = _mdps(generator)["dense"]
    reward = torch.randn(6, 3, generator=generator)
    q, values = mi.optimal_q(mdp, reward, return_values=True)
    exact = mi.mdp.policy_iteration(mdp, reward)
    torch.testing.assert_close(q, exact.q)
    torch.testing.assert_close(values, exact.values)


def _trajectory(mdp, generator, steps=25, scale=0.02):
    """A random walk of rewards that crosses a few region boundaries."""
    reward = torch.randn(mdp.num_states, generator=generator)
    out = []
    for _ in range(steps):
        reward = reward + scale * torch.randn(mdp.num_states, generator=generator)
        out.append(reward.clone())
    return out


def test_cached_warm_and_cold_give_identical_values_and_gradients(generator):
    mdp = envs.gridworld_mdp(6, 2)
    weights = torch.randn(36, 4, generator=generator)
    results = {}
    for mode in ("cached", "warm", "cold"):
        module = mi.OptimalQ(mdp, mode=mode)
        out = []
        for reward in _trajectory(mdp, torch.Generator().manual_seed(5)):
            reward = reward.clone().requires_grad_()
            q, values = module(reward, return_values=True)
            ((weights * q).sum() + values.sum()).backward()
            out.append((q.detach(), values.detach(), reward.grad))
        results[mode] = (out, module.cache_info())
    for mode in ("warm", "cold"):
        for (q1, v1, g1), (q2, v2, g2) in zip(results["cached"][0], results[mode][0], strict=True):
            assert torch.equal(q1, q2) and torch.equal(v1, v2) and torch.equal(g1, g2)
    cached, warm, cold = (results[m][1] for m in ("cached", "warm", "cold"))
    assert cached.hits > 0 and cached.solves < warm.solves == cold.solves == 25
    assert cached.factorizations < warm.factorizations < cold.factorizations


def test_small_steps_hit_and_region_changes_miss():
    mdp = envs.chain_mdp()
    module = mi.OptimalQ(mdp)
    module(torch.tensor([0.1, 0.0, 0.0, 0.0, 1.0]))
    assert module.cache_info().misses == 1
    module(torch.tensor([0.1001, 0.0, 0.0, 0.0, 1.0]))
    info = module.cache_info()
    assert (info.hits, info.misses, info.regions) == (1, 1, 1)
    module(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.1]))  # jumping back to s1 is now optimal
    info = module.cache_info()
    assert (info.hits, info.misses, info.regions) == (1, 2, 2)
    module(torch.tensor([0.09, 0.0, 0.0, 0.0, 0.99]))  # back to the first region: an older entry
    info = module.cache_info()
    assert (info.hits, info.misses, info.regions, info.tests) == (2, 2, 2, 4)
    assert info.hit_rate == 0.5


def test_lru_eviction_and_scan_limit():
    mdp = envs.chain_mdp()
    module = mi.OptimalQ(mdp, cache_size=1)
    module(torch.tensor([0.1, 0.0, 0.0, 0.0, 1.0]))
    module(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.1]))
    assert module.cache_info().regions == 1
    module(torch.tensor([0.1, 0.0, 0.0, 0.0, 1.0]))  # evicted: solved again
    assert module.cache_info().misses == 3
    module.cache_clear()
    assert module.cache_info() == mi.qstar.CacheInfo(0, 0, 0, 0, 0, 0, 1)


def test_the_memory_budget_bounds_the_cache_and_changes_no_value(generator):
    mdp = envs.gridworld_mdp(8, 2)
    one = mi.OptimalQ(mdp)
    rewards = [
        mdp.linear_reward(torch.randn(mdp.num_features, generator=generator, dtype=torch.float64)) for _ in range(6)
    ]
    one(rewards[0])
    region_bytes = one.cache_info().held_bytes
    assert region_bytes > 8 * 64  # a sparse LU of 64 states: values and indices
    budget = int(2.5 * region_bytes)
    bounded, unbounded = mi.OptimalQ(mdp, cache_bytes=budget), mi.OptimalQ(mdp, cache_bytes=None)
    for reward in rewards + rewards[::-1]:
        torch.testing.assert_close(bounded(reward), unbounded(reward), rtol=0, atol=0)
        assert bounded.cache_info().held_bytes <= budget
    assert bounded.cache_info().regions == 2 < unbounded.cache_info().regions == 6
    tiny = mi.OptimalQ(mdp, cache_bytes=1)  # below one region: the newest is still kept
    tiny(rewards[0])
    tiny(rewards[0])
    assert (tiny.cache_info().regions, tiny.cache_info().hits) == (1, 1)
    tiny.cache_clear()
    assert tiny.cache_info().held_bytes == 0


@pytest.mark.parametrize("backend", ["dense", "sparse_lu", "iterative"])
def test_every_factorization_reports_its_memory(backend, generator):
    from torch_mapirl.mdp._linalg import factorize

    dense = torch.eye(30, dtype=torch.float64) - 0.5 * torch.rand(30, 30, generator=generator, dtype=torch.float64) / 30
    matrix = dense if backend == "dense" else dense.to_sparse_csr()
    held = factorize(matrix, backend).nbytes
    assert 30 * 8 <= held <= 4 * 30 * 30 * 12  # at least a vector, at most a few dense copies


def test_module_errors(generator):
    mdp = envs.chain_mdp()
    with pytest.raises(mi.errors.ArgumentError, match="mode must be one of"):
        mi.OptimalQ(mdp, mode="lazy")
    with pytest.raises(mi.errors.ArgumentError, match="cache_size must be an int >= 1; got 0"):
        mi.OptimalQ(mdp, cache_size=0)
    with pytest.raises(mi.errors.ArgumentError, match="cache_bytes must be an int >= 1 or None; got 0"):
        mi.OptimalQ(mdp, cache_bytes=0)
    with pytest.raises(mi.errors.ArgumentError, match=r"reward must have shape \(\.\.\., 5\)"):
        mi.OptimalQ(mdp)(torch.ones(4))


@pytest.mark.parametrize("state_only", [True, False])
def test_presweeps_change_no_value_or_gradient_and_save_factorizations(generator, state_only):
    # forced on a small gridworld ("auto" turns them on from 10 000 states)
    mdp = envs.gridworld_mdp(16, 4)
    action_bonus = 0.05 * torch.rand(mdp.num_states, mdp.num_actions, generator=generator, dtype=torch.float64)

    def reward_of(w):
        reward = mdp.linear_reward(w)
        return reward if state_only else reward[:, None] + action_bonus

    weight = torch.randn(mdp.num_features, generator=generator, dtype=torch.float64)
    steps = [
        weight + 0.3 * k * torch.randn(mdp.num_features, generator=generator, dtype=torch.float64) for k in range(8)
    ]
    modules = {
        "cold": mi.OptimalQ(mdp, mode="cold"),
        "cached": mi.OptimalQ(mdp, presweeps=0),
        "swept": mi.OptimalQ(mdp, presweeps=400),
    }
    for w in steps:
        results = {}
        for name, module in modules.items():
            w = w.clone().requires_grad_(True)
            q = module(reward_of(w))
            (grad,) = torch.autograd.grad((q * torch.linspace(0, 1, q.numel()).view_as(q)).sum(), w)
            results[name] = (q.detach(), grad)
        for name in ("cached", "swept"):
            torch.testing.assert_close(results[name][0], results["cold"][0], rtol=0, atol=1e-10)
            torch.testing.assert_close(results[name][1], results["cold"][1], rtol=0, atol=1e-10)
    swept, cached = modules["swept"].cache_info(), modules["cached"].cache_info()
    assert swept.sweeps > 0 and cached.sweeps == 0
    assert swept.factorizations < cached.factorizations
    assert mi.OptimalQ(mdp).presweeps == 0 and mi.OptimalQ(envs.gridworld_mdp(100, 4)).presweeps == 400


def test_auto_presweeps_rise_to_the_huge_cap_from_its_state_count(monkeypatch):
    import torch_mapirl.qstar._module as solve

    # a 10⁶-state MDP is too big for a unit test: lower the threshold to a 20×20 grid
    monkeypatch.setattr(solve, "PRESWEEP_HUGE_STATES", 400)
    assert mi.OptimalQ(envs.gridworld_mdp(20, 4)).presweeps == solve.PRESWEEP_HUGE_MAX == 2000
    assert mi.OptimalQ(envs.gridworld_mdp(19, 4)).presweeps == 0  # below both thresholds
    assert mi.OptimalQ(envs.gridworld_mdp(20, 4), presweeps=7).presweeps == 7


@pytest.mark.parametrize("state_only", [True, False])
def test_the_first_solve_sweeps_up_from_the_lowest_value_and_matches_policy_iteration(generator, state_only):
    # no region is held yet: the sweeps start from min(min R, 0) / (1 − γ), a lower bound of V*
    mdp = envs.gridworld_mdp(16, 4)
    reward = mdp.linear_reward(torch.randn(mdp.num_features, generator=generator, dtype=torch.float64))
    if not state_only:
        reward = reward[:, None] + 0.05 * torch.rand(mdp.num_states, mdp.num_actions, generator=generator)
    reference = mi.mdp.policy_iteration(mdp, reward)
    swept = mi.OptimalQ(mdp, presweeps=400)
    q, values = swept(reward, return_values=True)
    torch.testing.assert_close(q, reference.q, rtol=0, atol=1e-10)
    torch.testing.assert_close(values, reference.values, rtol=0, atol=1e-10)
    info = swept.cache_info()
    assert info.sweeps > 0 and info.misses == 1
    assert info.factorizations < reference.iterations
