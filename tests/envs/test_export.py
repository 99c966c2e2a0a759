"""to_tabular_mdp: our envs round-trip, gymnasium's toy-text envs convert with absorbing terminals."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import torch_mapirl as mi
from torch_mapirl import envs


def test_our_gridworld_round_trips():
    env = gym.make("torch_mapirl/GridWorld-v0", size=6, block=3)
    model = envs.to_tabular_mdp(env)
    direct = envs.gridworld_mdp(6, 3)
    torch.testing.assert_close(model.mdp.transition_matrix.to_dense(), direct.transition_matrix.to_dense())
    torch.testing.assert_close(model.mdp.features.to_dense(), direct.features.to_dense())
    assert model.mdp.discount == 0.99 and not model.terminal.any()
    torch.testing.assert_close(model.reward[:, 0], direct.linear_reward(env.unwrapped.weights))


def test_chain_round_trips():
    model = envs.to_tabular_mdp(envs.ChainEnv())
    torch.testing.assert_close(model.mdp.transitions, envs.chain_mdp().transitions)
    assert model.mdp.discount == 0.9


def test_frozen_lake_matches_its_own_model():
    env = gym.make("FrozenLake-v1")
    model = envs.to_tabular_mdp(env, discount=0.95)
    P = env.unwrapped.P
    T = model.mdp.transitions
    for s in range(16):
        for a in range(4):
            expected = np.zeros(16)
            for prob, nxt, _, _ in P[s][a]:
                expected[nxt] += prob
            np.testing.assert_allclose(T[s, a].numpy(), expected, atol=1e-12)
    goal = 15
    assert model.terminal[goal] and model.terminal[5]  # goal and a hole
    # reaching the goal pays 1 in expectation only from its neighbours
    assert model.reward[14, 2].item() == pytest.approx(1 / 3)
    assert model.reward[goal].abs().sum() == 0
    np.testing.assert_allclose(model.mdp.initial.numpy(), env.unwrapped.initial_state_distrib)


def test_cliff_walking_goal_becomes_absorbing():
    model = envs.to_tabular_mdp(gym.make("CliffWalking-v1"))
    goal = 47
    assert model.terminal.nonzero().flatten().tolist() == [goal]
    assert bool((model.mdp.transitions[goal, :, goal] == 1).all())
    value = float(model.mdp.initial @ mi.policy_iteration(model.mdp, model.reward).values)
    # the optimal path walks 13 steps along the cliff edge at −1 each
    assert value == pytest.approx(-sum(0.99**t for t in range(13)))


def test_taxi_converts_sparse_and_solves():
    model = envs.to_tabular_mdp(gym.make("Taxi-v4"))
    assert model.mdp.num_states == 500 and model.mdp.num_actions == 6
    assert model.mdp.is_sparse and int(model.terminal.sum()) == 4
    result = mi.policy_iteration(model.mdp, model.reward)
    assert float(model.mdp.initial @ result.values) > 0  # every start can deliver with profit
    # value iteration stops at a sweep change of 1e-12 of the centred values (|V − 5/(1−γ)| ≈ 500
    # here), so it is within γ/(1−γ)·5e-10 ≈ 5e-8 of the fixed point
    swept = mi.value_iteration(model.mdp, model.reward).values
    torch.testing.assert_close(result.values, swept, atol=1e-7, rtol=0)


def test_envs_without_a_model_are_rejected():
    with pytest.raises(mi.ArgumentError, match="no FrozenLake-style transition model P"):
        envs.to_tabular_mdp(gym.make("CartPole-v1"))
