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
    value = float(model.mdp.initial @ mi.mdp.policy_iteration(model.mdp, model.reward).values)
    # the optimal path walks 13 steps along the cliff edge at −1 each
    assert value == pytest.approx(-sum(0.99**t for t in range(13)))


def test_taxi_converts_sparse_and_solves():
    model = envs.to_tabular_mdp(gym.make("Taxi-v4"))
    assert model.mdp.num_states == 500 and model.mdp.num_actions == 6
    assert model.mdp.is_sparse and int(model.terminal.sum()) == 4
    result = mi.mdp.policy_iteration(model.mdp, model.reward)
    assert float(model.mdp.initial @ result.values) > 0  # every start can deliver with profit
    # value iteration stops at a sweep change of 1e-12 of the centred values (|V − 5/(1−γ)| ≈ 500
    # here), so it is within γ/(1−γ)·5e-10 ≈ 5e-8 of the fixed point
    swept = mi.mdp.value_iteration(model.mdp, model.reward).values
    torch.testing.assert_close(result.values, swept, atol=1e-7, rtol=0)


def test_envs_without_a_model_are_rejected():
    with pytest.raises(mi.errors.ArgumentError, match="no FrozenLake-style transition model P"):
        envs.to_tabular_mdp(gym.make("CartPole-v1"))


def test_toy_text_envs_get_one_hot_features_by_default_and_a_linear_reward_fits():
    model = envs.to_tabular_mdp(gym.make("FrozenLake-v1"))
    features = model.mdp.features.to_dense()
    assert torch.equal(features, torch.eye(16, dtype=torch.float64))
    assert envs.to_tabular_mdp(gym.make("FrozenLake-v1"), features=None).mdp.features is None
    own = envs.to_tabular_mdp(gym.make("torch_mapirl/GridWorld-v0", size=6, block=3)).mdp
    assert own.num_features == 4  # our envs keep their block features under "auto"
    reward = mi.LinearReward(model.mdp, torch.zeros(16, dtype=torch.float64))
    assert tuple(reward().shape) == (16,)
    with pytest.raises(mi.errors.ArgumentError, match="features must be 'auto', 'one_hot', a tensor or None"):
        envs.to_tabular_mdp(gym.make("FrozenLake-v1"), features="onehot")


@pytest.mark.parametrize("name", ["FrozenLake-v1", "Taxi-v4"])
def test_sampling_with_the_terminal_mask_ends_at_the_terminal_state(name):
    model = envs.to_tabular_mdp(gym.make(name))
    policy = mi.mdp.policy_iteration(model.mdp, model.reward).policy
    free = mi.Demonstrations.sample(model.mdp, policy, 100, 50, 0)
    ended = mi.Demonstrations.sample(model.mdp, policy, 100, 50, 0, terminal=model.terminal)
    idle_before = int(sum(int(model.terminal[free.states[m]].sum()) for m in range(100)))
    assert idle_before > 0  # without the mask the expert idles in absorbing states
    for m in range(100):
        length = int(ended.lengths[m])
        steps = ended.states[m, :length]
        assert not bool(model.terminal[steps].any())  # no step is taken in a terminal state
        assert torch.equal(steps, free.states[m, :length])  # the same draws, cut
        if length < 50:  # it ended because the next state is terminal
            assert bool(model.terminal[free.states[m, length]])
    with pytest.raises(mi.errors.ArgumentError, match=r"terminal must be a \(\d+,\) bool mask"):
        mi.Demonstrations.sample(model.mdp, policy, 2, 5, 0, terminal=model.terminal.float())


def test_env_ids_resolve_in_a_fresh_interpreter_through_the_module_prefix():
    # gymnasium 1.x has no plugin entry points (load_plugin_envs was removed in 1.0); its
    # "module:id" form imports the module that registers the ids
    import subprocess
    import sys

    code = (
        "import gymnasium as gym; "
        "env = gym.make('torch_mapirl.envs:torch_mapirl/GridWorld-v0', size=4, block=2); "
        "print(env.unwrapped.mdp.num_states)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "16"
    import gymnasium.envs.registration as registration

    assert not hasattr(registration, "load_plugin_envs")


@pytest.mark.parametrize("field, value", [("reward", float("nan")), ("reward", float("inf")), ("prob", float("nan"))])
def test_a_model_with_a_non_finite_entry_is_refused_naming_it(field, value):
    env = gym.make("FrozenLake-v1", is_slippery=False).unwrapped
    model = {s: {a: list(outcomes) for a, outcomes in actions.items()} for s, actions in env.P.items()}
    prob, next_state, reward, done = model[5][2][0]
    model[5][2][0] = (value, next_state, reward, done) if field == "prob" else (prob, next_state, value, done)
    env.P = model
    with pytest.raises(mi.errors.ArgumentError, match=r"env.P\[5\]\[2\]\[0\] = .*must be finite"):
        envs.to_tabular_mdp(env)
