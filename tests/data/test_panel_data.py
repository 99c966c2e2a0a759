"""Demonstrations from pairs and panel tables, and transitions estimated from observed moves."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl.estimation import estimate_transitions, increment_transitions


def _table():
    # two units, rows shuffled; unit "b" skips period 3, so it splits into two runs
    return {
        "id": np.array(["b", "a", "a", "b", "a", "b"]),
        "period": np.array([4, 2, 1, 1, 3, 2]),
        "state": np.array([5, 1, 0, 3, 2, 4]),
        "action": np.array([1, 0, 1, 0, 0, 1]),
    }


def test_from_table_sorts_splits_at_gaps_and_keeps_every_row():
    demos = mi.Demonstrations.from_table(_table())
    assert [demos[m][0].tolist() for m in range(len(demos))] == [[0, 1, 2], [3, 4], [5]]
    assert [demos[m][1].tolist() for m in range(len(demos))] == [[1, 0, 0], [0, 1], [1]]


def test_from_table_reads_a_pandas_frame_like_a_dict():
    pandas = pytest.importorskip("pandas")
    frame = pandas.DataFrame(_table())
    expected = mi.Demonstrations.from_table(_table())
    demos = mi.Demonstrations.from_table(frame)
    assert torch.equal(demos.states, expected.states) and torch.equal(demos.lengths, expected.lengths)


def test_from_table_without_units_or_periods():
    table = {"s": [2, 1, 0], "a": [0, 0, 1]}
    demos = mi.Demonstrations.from_table(table, state="s", action="a", unit=None, period=None)
    assert demos[0][0].tolist() == [2, 1, 0]


def test_from_pairs_counts_like_trajectories():
    mdp = random_mdp(6, 3)
    trajectories = mi.Demonstrations(torch.tensor([[0, 1, 2], [3, 4, 5]]), torch.tensor([[0, 1, 2], [2, 1, 0]]))
    pairs = mi.Demonstrations.from_pairs(trajectories.states.flatten(), trajectories.actions.flatten())
    assert len(pairs) == 6 and pairs.total_steps == 6
    torch.testing.assert_close(pairs.counts(mdp), trajectories.counts(mdp))


@pytest.mark.parametrize(
    ("table", "kwargs", "message"),
    [
        (
            {"state": [0, 1], "action": [0]},
            {"unit": None, "period": None},
            "column 'action' has 1 rows but column 'state' has 2",
        ),
        (
            {"state": [0, 1.5], "action": [0, 1]},
            {"unit": None, "period": None},
            r"column 'state'\[1\] = 1.5 is not an integer",
        ),
        ({"state": [0, -1], "action": [0, 1]}, {"unit": None, "period": None}, r"column 'state'\[1\] = -1 is negative"),
        ({"state": [0], "action": [0]}, {}, "the table has no unit column 'id'"),
        (
            {"id": [7, 7], "period": [1, 1], "state": [0, 1], "action": [0, 0]},
            {},
            "'period' repeats within a unit: table rows 0 and 1",
        ),
        ({"state": [], "action": []}, {"unit": None, "period": None}, "is empty"),
    ],
)
def test_bad_tables_name_the_column_and_row(table, kwargs, message):
    with pytest.raises(mi.errors.DemonstrationError, match=message):
        mi.Demonstrations.from_table(table, **kwargs)


def test_from_pairs_refuses_mismatched_lengths():
    with pytest.raises(mi.errors.DemonstrationError, match="same number of pairs; got 2 and 1"):
        mi.Demonstrations.from_pairs([0, 1], [0])
    with pytest.raises(mi.errors.DemonstrationError, match="must be a pandas DataFrame or a mapping"):
        mi.Demonstrations.from_table([1, 2, 3])


def test_count_estimate_converges_to_the_true_transitions():
    generator = torch.Generator().manual_seed(0)
    mdp = random_mdp(5, 2, generator=generator)
    uniform = torch.full((5, 2), 0.5, dtype=torch.float64)
    demos = mi.Demonstrations.sample(mdp, uniform, 200, 100, generator)
    estimate = estimate_transitions(demos, 5, 2)
    assert estimate.num_moves == 200 * 99
    assert float((estimate.transitions - mdp.dense_transitions()).abs().max()) < 0.03
    counts = estimate.counts
    by_hand = float((counts[counts > 0] * estimate.transitions[counts > 0].log()).sum())
    assert estimate.log_likelihood == pytest.approx(by_hand)


def test_counts_refuse_a_pair_never_left_unless_smoothed_or_absorbing():
    demos = mi.Demonstrations(torch.tensor([[0, 1, 0]]), torch.tensor([[0, 0, 0]]))
    with pytest.raises(mi.errors.DemonstrationError, match="state 0 under action 1 is never left"):
        estimate_transitions(demos, 2, 2)
    smoothed = estimate_transitions(demos, 2, 2, smoothing=1.0)
    torch.testing.assert_close(smoothed.transitions[0, 0], torch.tensor([1 / 3, 2 / 3], dtype=torch.float64))
    torch.testing.assert_close(smoothed.transitions[0, 1], torch.tensor([0.5, 0.5], dtype=torch.float64))
    stay = estimate_transitions(demos, 2, 2, unobserved="stay")
    torch.testing.assert_close(stay.transitions[1, 1], torch.tensor([0.0, 1.0], dtype=torch.float64))


def test_increments_with_a_reset_and_an_absorbing_top_state():
    # states 0 → 1 → 3 (keep: +1, +2), replace at 3 → 0 (+0 from the reset), 0 → 0 (+0)
    demos = mi.Demonstrations(torch.tensor([[0, 1, 3, 0, 0]]), torch.tensor([[0, 0, 1, 0, 0]]))
    estimate = estimate_transitions(demos, 4, 2, form="increments", resets={1: 0})
    torch.testing.assert_close(estimate.increment_probabilities, torch.tensor([0.5, 0.25, 0.25], dtype=torch.float64))
    torch.testing.assert_close(estimate.transitions.sum(-1), torch.ones(4, 2, dtype=torch.float64))
    assert float(estimate.transitions[3, 0, 3]) == 1.0  # the top state absorbs every rise
    assert float(estimate.transitions[2, 1, 0]) == 0.5  # a replacement restarts from state 0
    assert estimate.mdp(0.9).num_states == 4
    se = estimate.increment_standard_errors()
    torch.testing.assert_close(se, torch.sqrt(torch.tensor([0.25, 0.1875, 0.1875], dtype=torch.float64) / 4))


def test_increments_refuse_a_fall_without_a_reset():
    demos = mi.Demonstrations(torch.tensor([[2, 0]]), torch.tensor([[1, 0]]))
    with pytest.raises(mi.errors.DemonstrationError, match="move 0 goes down, from state 2 to 0 under action 1"):
        estimate_transitions(demos, 3, 2, form="increments")
    with pytest.raises(mi.errors.ArgumentError, match="resets maps action 5"):
        estimate_transitions(demos, 3, 2, form="increments", resets={5: 0})
    with pytest.raises(mi.errors.ArgumentError, match="belong to form='increments'"):
        estimate_transitions(demos, 3, 2, resets={1: 0})
    with pytest.raises(mi.errors.ArgumentError, match="probabilities must sum to 1"):
        increment_transitions([0.5, 0.4], 3, 2)
    with pytest.raises(mi.errors.DemonstrationError, match="no moves"):
        estimate_transitions(mi.Demonstrations.from_pairs([0, 1], [0, 1]), 3, 2)
