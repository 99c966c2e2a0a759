"""The chain and gridworld: exact model facts, the gymnasium envs and their agreement."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import torch_mapirl as mi
from torch_mapirl import envs


def test_chain_optimal_q_matches_the_spec():
    mdp = envs.chain_mdp()
    result = mi.mdp.policy_iteration(mdp, torch.tensor(envs.CHAIN_TRUE_REWARD))
    torch.testing.assert_close(result.q[0], torch.tensor([2.144, 2.030]), atol=5e-4, rtol=0)
    assert result.policy.tolist() == [0] * 5
    # the linear reward over the endpoint features reproduces the state reward
    torch.testing.assert_close(mdp.linear_reward(torch.tensor([0.1, 1.0])), torch.tensor(envs.CHAIN_TRUE_REWARD))
    assert envs.chain_mdp(features="states").num_features == 5


def test_chain_dynamics():
    T = envs.chain_mdp().transitions
    assert T[0, 0, 1] == 0.6 and T[0, 0, 0] == 0.4  # a left move at s1 stays
    assert T[4, 0, 4] == 0.6 and T[4, 0, 3] == 0.4  # a right move at s5 stays
    assert bool((T[:, 1, 0] == 1).all())


def test_gridworld_slip_and_walls():
    mdp = envs.gridworld_mdp(5, 1, sparse=False)
    T = mdp.transitions
    centre = 2 * 5 + 2
    north, south, west, east = centre - 5, centre + 5, centre - 1, centre + 1
    for action, target in enumerate((north, south, west, east)):
        row = T[centre, action]
        assert row[target].item() == pytest.approx(0.775)
        others = [t for t in (north, south, west, east) if t != target]
        assert row[others].tolist() == pytest.approx([0.075] * 3)
    # corner (0, 0): north and west hit walls and stay put
    corner = T[0]
    assert corner[0, 0].item() == pytest.approx(0.775 + 0.075)  # north intended + west slip
    assert corner[0, 5].item() == pytest.approx(0.075) and corner[0, 1].item() == pytest.approx(0.075)
    assert corner[3, 1].item() == pytest.approx(0.775) and corner[3, 0].item() == pytest.approx(0.15)
    assert (T > 0).sum(-1).max() <= 4


def test_gridworld_features_are_sparse_blocks():
    mdp = envs.gridworld_mdp(24, 4)
    assert mdp.features.layout == torch.sparse_csr and mdp.num_features == 36
    dense = mdp.features.to_dense()
    assert bool((dense.sum(1) == 1).all()) and bool((dense.sum(0) == 16).all())
    row, col = 9, 14
    assert dense[row * 24 + col].argmax().item() == (row // 4) * 6 + col // 4
    assert envs.gridworld_mdp(10, 3).num_features == 16  # partial blocks round up
    torch.testing.assert_close(mdp.initial, torch.full((576,), 1 / 576))


def test_gridworld_dense_and_sparse_agree(generator):
    sparse, dense = envs.gridworld_mdp(8, 2), envs.gridworld_mdp(8, 2, sparse=False)
    torch.testing.assert_close(sparse.transition_matrix.to_dense(), dense.transition_matrix)
    reward = sparse.linear_reward(envs.sample_gridworld_weights(16, generator))
    a, b = mi.mdp.policy_iteration(sparse, reward), mi.mdp.policy_iteration(dense, reward)
    torch.testing.assert_close(a.values, b.values)
    assert torch.equal(a.policy, b.policy)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"size": 0}, "size must be an int >= 1"),
        ({"size": 4, "block": 5}, "block must be <= size"),
        ({"slip": 1.5}, r"slip must lie in \[0, 1\]"),
        ({"discount": 1.5}, r"discount must lie in \[0, 1\]"),
    ],
)
def test_gridworld_argument_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        envs.gridworld_mdp(**kwargs)


def test_true_weights_are_truncated_gaussians(generator):
    weights = envs.sample_gridworld_weights(20000, generator)
    assert weights.abs().max() <= 1.0
    assert weights.std().item() == pytest.approx(0.1, rel=0.03)
    wide = envs.sample_gridworld_weights(20000, generator, std=1.0)
    assert wide.abs().max() <= 1.0 and (wide.abs() == 1.0).sum() == 0
    clipped = envs.sample_gridworld_weights(20000, generator, std=1.0, mode="clip")
    assert (clipped.abs() == 1.0).sum() > 1000


@pytest.mark.parametrize("env_id", sorted(envs.ENV_IDS))
def test_registered_envs_pass_check_env_and_render(env_id):
    check_env(gym.make(env_id).unwrapped)
    text = gym.make(env_id, render_mode="ansi")
    text.reset(seed=3)
    assert isinstance(text.render(), str) and text.render()
    image = gym.make(env_id, render_mode="rgb_array")
    image.reset(seed=3)
    frame = image.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3


def test_reset_seed_repeats_and_time_limit():
    env = gym.make("torch_mapirl/GridWorld-v0", size=6, block=2)
    first = [env.reset(seed=11)[0] for _ in range(2)]
    assert first[0] == first[1]
    steps = 0
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            break
    assert steps == 50 and not terminated


@pytest.mark.parametrize("make", [lambda: envs.ChainEnv(), lambda: envs.GridWorldEnv(size=4, block=2)])
def test_env_steps_follow_the_tabular_model(make):
    env = make()
    mdp = env.mdp
    S, A = mdp.num_states, mdp.num_actions
    counts = np.zeros((S, A, S))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40000):
        state = env.s
        action = int(rng.integers(A))
        next_state, reward, _, _, _ = env.step(action)
        counts[state, action, next_state] += 1
        assert reward == pytest.approx(env.reward[state, action])
        if rng.random() < 0.05:  # restart sometimes so that every state is visited
            env.reset(seed=int(rng.integers(1 << 30)))
    visited = counts.sum(-1) > 200
    frequencies = counts / np.maximum(counts.sum(-1, keepdims=True), 1)
    model = mdp.dense_transitions().numpy()
    np.testing.assert_allclose(frequencies[visited], model[visited], atol=0.06)
    assert visited.mean() > 0.9
    assert counts[model == 0].sum() == 0


def test_gridworld_env_reward_is_the_linear_reward():
    weights = torch.linspace(-1, 1, 4)
    env = envs.GridWorldEnv(size=4, block=2, weights=weights)
    np.testing.assert_allclose(env.reward[:, 0], env.mdp.linear_reward(weights).numpy())
    default = envs.GridWorldEnv(size=4, block=2)
    assert default.weights.abs().max() <= 1 and default.weights.shape == (4,)


def test_render_mode_is_validated():
    with pytest.raises(ValueError, match="render_mode must be one of"):
        envs.ChainEnv(render_mode="human")
