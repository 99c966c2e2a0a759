"""Demonstrations: validation, seeded sampling, empirical statistics, persistence."""

from __future__ import annotations

import re

import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp


@pytest.fixture
def mdp(generator):
    return random_mdp(4, 2, discount=0.5, generator=generator, num_features=3)


def test_hand_computed_statistics(mdp):
    demos = mi.Demonstrations([[0, 1, 1], [2, 1]], [[1, 0, 1], [0, 0]])
    assert demos.is_ragged and demos.total_steps == 5 and len(demos) == 2
    counts = torch.zeros(4, 2)
    counts[0, 1], counts[1, 0], counts[1, 1], counts[2, 0] = 1, 2, 1, 1
    torch.testing.assert_close(demos.counts(mdp), counts)
    expected_policy = torch.tensor([[0.0, 1.0], [2 / 3, 1 / 3], [1.0, 0.0], [0.0, 0.0]])
    torch.testing.assert_close(demos.empirical_policy(mdp), expected_policy)
    torch.testing.assert_close(demos.visitation(mdp), torch.tensor([0.2, 0.6, 0.2, 0.0]))
    occupancy = torch.zeros(4, 2)
    # trajectory 0: (0,1) at t=0, (1,0) at t=1, (1,1) at t=2; trajectory 1: (2,0) t=0, (1,0) t=1
    occupancy[0, 1] += 1
    occupancy[1, 0] += 0.5 + 0.5
    occupancy[1, 1] += 0.25
    occupancy[2, 0] += 1
    torch.testing.assert_close(demos.occupancy(mdp), occupancy / 2)
    torch.testing.assert_close(demos.occupancy(mdp, discount=1.0), counts / 2)
    torch.testing.assert_close(demos.feature_expectations(mdp), mdp.features.t() @ (occupancy / 2).sum(1))
    states, actions = demos[1]
    assert states.tolist() == [2, 1] and actions.tolist() == [0, 0]


def test_seeded_sampling_repeats_and_dense_equals_sparse(generator):
    dense = random_mdp(6, 3, discount=0.9, generator=generator, density=0.5)
    sparse = mi.TabularMDP(dense.transitions.to_sparse(), 0.9, dense.initial)
    policy = torch.randint(0, 3, (6,), generator=generator)
    first = mi.Demonstrations.sample(dense, policy, 5, 20, torch.Generator().manual_seed(7))
    again = mi.Demonstrations.sample(dense, policy, 5, 20, 7)
    other = mi.Demonstrations.sample(sparse, policy, 5, 20, torch.Generator().manual_seed(7))
    assert torch.equal(first.states, again.states) and torch.equal(first.actions, again.actions)
    assert torch.equal(first.states, other.states)
    assert torch.equal(first.actions, policy[first.states])
    different = mi.Demonstrations.sample(dense, policy, 5, 20, 8)
    assert not torch.equal(first.states, different.states)


def test_sampled_transitions_match_the_model(generator):
    mdp = random_mdp(4, 2, discount=0.9, generator=generator, density=0.7)
    policy = torch.full((4, 2), 0.5)
    demos = mi.Demonstrations.sample(mdp, policy, 400, 60, generator)
    pairs = torch.zeros(4, 2, 4)
    s, a = demos.states, demos.actions
    pairs.index_put_(
        (s[:, :-1].reshape(-1), a[:, :-1].reshape(-1), s[:, 1:].reshape(-1)),
        torch.ones(s[:, 1:].numel()),
        accumulate=True,
    )
    frequencies = pairs / pairs.sum(-1, keepdim=True).clamp_min(1)
    # every (s, a) is visited thousands of times: frequencies are within ~0.03 of P
    torch.testing.assert_close(frequencies, mdp.transitions, atol=0.05, rtol=0)
    assert bool((pairs[mdp.transitions == 0] == 0).all())  # impossible moves never happen
    start = torch.bincount(s[:, 0], minlength=4) / 400
    torch.testing.assert_close(start, mdp.initial, atol=0.08, rtol=0)
    torch.testing.assert_close(demos.empirical_policy(mdp), torch.full((4, 2), 0.5), atol=0.05, rtol=0)


def test_save_load_round_trip(tmp_path, mdp):
    demos = mi.Demonstrations([[0, 1, 1], [2]], [[1, 0, 1], [0]])
    path = tmp_path / "demos.pt"
    demos.save(path)
    payload = torch.load(path, weights_only=True)
    assert payload["format"] == "torch_mapirl.Demonstrations"
    loaded = mi.Demonstrations.load(path)
    assert torch.equal(loaded.states, demos.states) and torch.equal(loaded.lengths, demos.lengths)
    torch.testing.assert_close(loaded.counts(mdp), demos.counts(mdp))
    assert [p.name for p in tmp_path.iterdir()] == ["demos.pt"]  # no temp file left behind
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(mi.errors.FileFormatError, match="other.pt' is not a demonstrations file"):
        mi.Demonstrations.load(tmp_path / "other.pt")


@pytest.mark.parametrize(
    "states, actions, message",
    [
        ([], [], "states must hold at least one trajectory; got none"),
        (torch.zeros(0, 5, dtype=torch.int64), torch.zeros(0, 5, dtype=torch.int64), "at least one trajectory"),
        ([[0, 1], []], [[0, 1], []], "states trajectory 1 is empty"),
        (
            torch.zeros(2, 3),
            torch.zeros(2, 3, dtype=torch.int64),
            "states must hold integer indices; trajectory 0 has dtype torch.float64",
        ),
        ([[0, 1, 2]], [[0, 1]], "trajectory 0 has 3 states but 2 actions"),
        ([[0], [1]], [[0]], "same number of trajectories; got 2 and 1"),
        ([[0, -1]], [[0, 0]], re.escape("states[0, 1] = -1 is negative")),
        (torch.zeros(5, dtype=torch.int64), torch.zeros(5, dtype=torch.int64), r"2-D \(M, H\) tensor"),
        ("abc", "abc", "must be a tensor or a sequence"),
    ],
)
def test_construction_errors(states, actions, message):
    with pytest.raises(mi.errors.DemonstrationError, match=message):
        mi.Demonstrations(states, actions)


def test_range_errors_against_an_mdp(mdp):
    demos = mi.Demonstrations([[0, 1], [2, 4]], [[0, 1], [1, 0]])
    with pytest.raises(
        mi.errors.DemonstrationError, match=re.escape("states[1, 1] = 4 is outside [0, 4) for this MDP")
    ):
        demos.counts(mdp)
    demos = mi.Demonstrations([[0, 1]], [[0, 2]])
    with pytest.raises(mi.errors.DemonstrationError, match=re.escape("actions[0, 1] = 2 is outside [0, 2)")):
        demos.occupancy(mdp)


def test_sample_argument_errors(mdp):
    policy = torch.zeros(4, dtype=torch.int64)
    with pytest.raises(mi.errors.DemonstrationError, match="num_trajectories must be an int >= 1; got 0"):
        mi.Demonstrations.sample(mdp, policy, 0, 5, 0)
    with pytest.raises(mi.errors.DemonstrationError, match="horizon must be an int >= 1; got 2.5"):
        mi.Demonstrations.sample(mdp, policy, 2, 2.5, 0)
    with pytest.raises(mi.errors.DemonstrationError, match="generator must be a torch.Generator or an int seed"):
        mi.Demonstrations.sample(mdp, policy, 2, 5, None)
    with pytest.raises(mi.errors.ArgumentError, match="not an action"):
        mi.Demonstrations.sample(mdp, torch.full((4,), 5), 2, 5, 0)


def test_padded_tensors_with_lengths_and_to():
    demos = mi.Demonstrations([[0, 1, 1], [2]], [[1, 0, 1], [0]])
    padded = mi.Demonstrations(
        torch.tensor([[0, 1, 1], [2, -5, 9]]), torch.tensor([[1, 0, 1], [0, 7, 7]]), lengths=[3, 1]
    )
    for name in ("states", "actions", "lengths", "mask"):
        assert torch.equal(getattr(padded, name), getattr(demos, name))
    moved = demos.to("cpu")
    assert type(moved) is mi.Demonstrations and moved is not demos
    for name in ("states", "actions", "lengths", "mask"):
        assert torch.equal(getattr(moved, name), getattr(demos, name))
    zeros = torch.zeros(2, 3, dtype=torch.int64)
    with pytest.raises(
        mi.errors.DemonstrationError, match=re.escape("lengths[1] = 4 is outside [1, 3], the width of states")
    ):
        mi.Demonstrations(zeros, zeros, lengths=[3, 4])
    with pytest.raises(mi.errors.DemonstrationError, match="lengths must be 2 integers"):
        mi.Demonstrations(zeros, zeros, lengths=[3])
    with pytest.raises(mi.errors.DemonstrationError, match="lengths needs states as a padded 2-D tensor"):
        mi.Demonstrations([[0]], [[0]], lengths=[1])
