"""The racetrack domain: the map, the model, the gymnasium env, episode statistics.

The domain is described in docs/math.md, The racetrack of Tables 3 and 4.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import torch_mapirl as mi
from torch_mapirl.envs import (
    FAST_EXPERT,
    SLOW_EXPERT,
    RaceTrackEnv,
    episode_statistics,
    load_track,
    racetrack_mdp,
    sample_episodes,
)
from torch_mapirl.envs._racetrack import STATISTICS

V = 3


@pytest.fixture(scope="module")
def track():
    return load_track()


@pytest.fixture(scope="module")
def mdp(track):
    return racetrack_mdp(track)


def _state(track, row, col, vx, vy):
    return int(track.index[row, col]) * V * V + vx * V + vy


def _row(mdp, state, action):
    dense = mdp.transition_matrix[action * mdp.num_states + state].to_dense()
    return {int(i): float(dense[i]) for i in torch.nonzero(dense).flatten()}


def test_default_map_has_350_locations_and_3150_states(track, mdp):
    assert track.num_locations == 350 and mdp.num_states == 3150 and mdp.num_actions == 5
    assert mdp.num_features == 5 and mdp.discount == 0.99
    dense = mdp.transition_matrix.to_dense()
    torch.testing.assert_close(dense.sum(1), torch.ones(5 * 3150))
    assert bool((mdp.features.sum(1) == 1).all())  # exactly one feature per state
    starts = np.flatnonzero(track.kinds == "S")
    assert float(mdp.initial.sum()) == pytest.approx(1.0)
    assert set(torch.nonzero(mdp.initial).flatten().tolist()) == {int(s) * 9 for s in starts}


def test_control_success_depends_on_net_velocity(track, mdp):
    # on-track (3, 3) at velocity (1, 0) (low): increase v_x succeeds w.p. 0.9 → (5, 3) at (2, 0),
    # fails w.p. 0.1 → keeps (1, 0) and moves to (3, 4)
    state = _state(track, 3, 3, 1, 0)
    assert _row(mdp, state, 0) == pytest.approx({_state(track, 3, 5, 2, 0): 0.9, _state(track, 3, 4, 1, 0): 0.1})
    # high net velocity (2, 1): decrease v_y succeeds w.p. 0.6
    state = _state(track, 1, 1, 2, 1)
    assert _row(mdp, state, 3) == pytest.approx({_state(track, 1, 3, 2, 0): 0.6, _state(track, 2, 3, 2, 1): 0.4})
    # keep is deterministic; clipping: increase v_x at 2 keeps 2
    assert _row(mdp, state, 4) == {_state(track, 2, 3, 2, 1): 1.0}
    assert _row(mdp, state, 0) == pytest.approx({_state(track, 2, 3, 2, 1): 1.0})


def test_leaving_the_racetrack_stops_the_car_in_place(track, mdp):
    # top row moving up is impossible, but moving right from the last on-track cell of row 0 at v_x = 2
    # lands on an 'x' cell: the car stays with velocity 0
    col = max(c for c in range(track.cols) if track.index[0, c] >= 0 and track.kinds[track.index[0, c]] != "#")
    state = _state(track, 0, col, 2, 0)
    assert _row(mdp, state, 4) == {_state(track, 0, col, 0, 0): 1.0}


def test_goal_resets_or_absorbs(track, mdp):
    goal = int(np.flatnonzero(track.kinds == "G")[0]) * 9
    assert _row(mdp, goal, 2) == pytest.approx({int(s): float(mdp.initial[s]) for s in torch.nonzero(mdp.initial)})
    absorbing = racetrack_mdp(track, goal="absorbing")
    assert _row(absorbing, goal, 2) == {goal: 1.0}


def test_env_dynamics_match_the_model_by_sampling(mdp):
    env = RaceTrackEnv()
    rng = np.random.default_rng(0)
    picks = [(int(s), int(a)) for s, a in zip(rng.integers(0, 3150, 12), rng.integers(0, 5, 12), strict=True)]
    for state, action in picks:
        expected = _row(mdp, state, action)
        counts: dict[int, int] = {}
        env.reset(seed=state)
        for _ in range(1500):
            env.s = state
            next_state, *_ = env.step(action)
            counts[next_state] = counts.get(next_state, 0) + 1
        assert set(counts) <= set(expected)
        for target, p in expected.items():
            assert abs(counts.get(target, 0) / 1500 - p) < 4 * np.sqrt(p * (1 - p) / 1500) + 1e-9


def test_env_checks_renders_and_terminates_at_the_goal():
    env = gym.make("torch_mapirl/RaceTrack-v0", render_mode="ansi")
    check_env(env.unwrapped, skip_render_check=True)
    state, _ = env.reset(seed=0)
    text = env.render()
    assert "A" in text and "velocity (0, 0)" in text
    raw = RaceTrackEnv(render_mode="rgb_array")
    raw.reset(seed=0)
    image = raw.render()
    assert image.dtype == np.uint8 and image.shape == (raw.track.rows * 16, raw.track.cols * 16, 3)
    policy = mi.mdp.policy_iteration(raw.mdp, raw.mdp.linear_reward(torch.tensor(FAST_EXPERT))).policy
    raw.reset(seed=1)
    for _ in range(100):
        _, _, terminated, _, _ = raw.step(int(policy[raw.s]))
        if terminated:
            break
    assert terminated and raw.track.kinds[raw.s // 9] == "G"


def test_rollout_counts_add_up_and_match_the_exact_statistics(mdp):
    policy = mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.tensor(FAST_EXPERT))).policy
    states, actions = sample_episodes(mdp, policy, 400, torch.Generator().manual_seed(0))
    features = mdp.features.to_dense()
    totals = torch.zeros(5, dtype=torch.float64)
    for episode in states:
        counts = features[episode].sum(0)
        on, off = float(counts[2:].sum()), float(counts[1])
        assert counts[0] == 1 and off + on + 1 == len(episode)  # goal step ends the episode
        totals += counts
    exact = episode_statistics(mdp, policy)
    assert exact["steps_ontrack"] == pytest.approx(exact["steps_zero"] + exact["steps_low"] + exact["steps_high"])
    assert exact["steps_to_goal"] == pytest.approx(exact["steps_offtrack"] + exact["steps_ontrack"] + 1)
    mean = totals / len(states)
    for i, name in enumerate(("steps_offtrack", "steps_zero", "steps_low", "steps_high")):
        assert abs(float(mean[i + 1]) - exact[name]) < 0.15, name
    assert abs(sum(len(e) for e in states) / len(states) - exact["steps_to_goal"]) < 0.3


def test_calibration_of_the_fast_expert_against_table_4(mdp):
    # the map was chosen so that the fast expert matches Table 4 (20.41 steps, 12.44 high)
    fast = episode_statistics(mdp, mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.tensor(FAST_EXPERT))).policy)
    assert fast["steps_to_goal"] == pytest.approx(20.41, abs=0.5)
    assert fast["steps_high"] == pytest.approx(12.44, abs=0.7)
    assert fast["steps_ontrack"] == pytest.approx(17.85, abs=0.3)
    slow = episode_statistics(mdp, mi.mdp.policy_iteration(mdp, mdp.linear_reward(torch.tensor(SLOW_EXPERT))).policy)
    assert slow["steps_to_goal"] > fast["steps_to_goal"] + 5 and slow["steps_high"] < 1  # it drives slowly
    assert set(fast) == {*STATISTICS, "reach_probability"} and fast["reach_probability"] == pytest.approx(1.0)


def test_no_reachable_state_is_cut_off_from_the_goal(mdp):
    # velocities are non-negative, so a badly drawn map can trap the car (e.g. a shoulder row below
    # the finish); every state reachable from the start line must still be able to reach a goal
    edges = (mdp.transition_matrix.to_dense().view(5, mdp.num_states, mdp.num_states).amax(0) > 0).to(torch.float64)

    def closure(seed, matrix):
        found = seed.clone()
        while True:
            grown = found | (matrix @ found.to(torch.float64) > 0)
            if bool((grown == found).all()):
                return found
            found = grown

    can_finish = closure(mdp.features[:, 0] > 0, edges)
    reachable = closure(mdp.initial > 0, edges.t())
    assert int((reachable & ~can_finish).sum()) == 0


def test_map_errors():
    with pytest.raises(mi.errors.ArgumentError, match="row 1 has 2 cells, expected 3"):
        load_track("S.G\n..\n")
    with pytest.raises(mi.errors.ArgumentError, match="row 0 has unknown cell '\\?'"):
        load_track("S?G\n...\n")
    with pytest.raises(mi.errors.ArgumentError, match="no goal cell 'G'"):
        load_track("S..\n...\n")
    with pytest.raises(mi.errors.ArgumentError, match="goal must be 'absorbing' or 'reset'; got 'stop'"):
        racetrack_mdp(goal="stop")
    with pytest.raises(mi.errors.ArgumentError, match="high_success must lie in \\[0, 1\\]; got 1.5"):
        racetrack_mdp(high_success=1.5)


def test_a_custom_map_builds():
    small = racetrack_mdp("S..#x\nS...G\n", goal="absorbing")
    assert small.num_states == 9 * 9 and small.num_features == 5
