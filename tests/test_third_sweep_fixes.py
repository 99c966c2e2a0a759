"""The third sweep's silently-wrong and NaN cases (issue 38), each against what it must do now."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from tests.helpers import random_mdp
from torch_mapirl.data import _serialize
from torch_mapirl.estimation import estimate_transitions, increment_transitions


def test_from_table_without_periods_keeps_an_interleaved_unit_whole_in_its_given_order():
    table = {"id": np.array([1, 2, 1, 2, 1, 2]), "state": np.arange(6), "action": np.array([0, 0, 1, 1, 0, 1])}
    demos = mi.Demonstrations.from_table(table, period=None)
    assert [demos[m][0].tolist() for m in range(len(demos))] == [[0, 2, 4], [1, 3, 5]]
    assert [demos[m][1].tolist() for m in range(len(demos))] == [[0, 1, 0], [0, 1, 1]]


@pytest.mark.parametrize("resets", [{"1": 0}, {1.5: 0}, {True: 0}, {1: "0"}, {1: 0.0}])
def test_resets_that_are_not_integers_are_refused_everywhere(resets):
    demos = mi.Demonstrations([[0, 1, 2, 3, 0, 1]], [[0, 0, 0, 1, 0, 0]])
    with pytest.raises(mi.errors.ArgumentError, match="must be an int >= 0"):
        estimate_transitions(demos, 5, 2, form="increments", resets=resets)
    with pytest.raises(mi.errors.ArgumentError, match="must be an int >= 0"):
        increment_transitions([0.5, 0.5], 5, 2, resets=resets)


def test_numpy_integer_resets_apply_in_the_estimate_and_in_its_transitions():
    demos = mi.Demonstrations([[0, 1, 2, 3, 0, 1]], [[0, 0, 0, 1, 0, 0]])
    plain = estimate_transitions(demos, 5, 2, form="increments", resets={1: 0})
    numpy_keys = estimate_transitions(demos, 5, 2, form="increments", resets={np.int64(1): np.int32(0)})
    torch.testing.assert_close(numpy_keys.transitions, plain.transitions, rtol=0, atol=0)
    assert float(plain.transitions[3, 1, 0]) + float(plain.transitions[3, 1, 1]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "prior",
    [mi.UniformPrior(-1.0, 1.0), mi.GaussianPrior(0.0, 1.0, -1.0, 1.0), mi.GaussianPrior(0.0, 1.0), mi.LaplacePrior()],
)
def test_a_prior_refuses_a_nan_coordinate(prior):
    theta = torch.tensor([0.0, math.nan, 0.5], dtype=torch.float64)
    with pytest.raises(mi.errors.ArgumentError, match=r"theta\[1\] is nan: a prior has no density there"):
        prior(theta)
    with pytest.raises(mi.errors.ArgumentError, match=r"theta\[1\] is nan"):
        prior.log_prob(theta)
    assert float(prior(torch.tensor([0.0, 0.25], dtype=torch.float64))) > -math.inf


def _soft_choice_posterior(model=None):
    generator = torch.Generator().manual_seed(0)
    mdp = random_mdp(5, 2, discount=0.9, generator=generator, num_features=2)
    policy = torch.softmax(torch.randn(5, 2, generator=generator, dtype=torch.float64), -1)
    demos = mi.Demonstrations.sample(mdp, policy, 20, 8, generator)
    return mi.LogPosterior(model or mi.LinearReward(mdp), None, mi.SoftChoiceLikelihood(mdp, demos))


def test_a_soft_choice_fit_resumes_its_own_checkpoint(tmp_path):
    path = tmp_path / "fit.pt"
    first = mi.fit_map(_soft_choice_posterior(), checkpoint=path)
    again = mi.fit_map(_soft_choice_posterior(), checkpoint=path)  # its evaluation counter must not fingerprint it
    torch.testing.assert_close(again.weight, first.weight)


def test_a_scaled_reward_fit_resumes_its_own_checkpoint(tmp_path):
    generator = torch.Generator().manual_seed(1)
    mdp = random_mdp(5, 2, generator=generator, num_features=2)
    demos = mi.Demonstrations.sample(mdp, torch.full((5, 2), 0.5, dtype=torch.float64), 10, 6, generator)

    def posterior():
        prior = mi.GaussianPrior(loc=[0.0, 0.0, 0.0], scale=[1.0, 1.0, 1.0])
        return mi.LogPosterior(mi.ScaledReward(mi.LinearReward(mdp)), prior, mi.BoltzmannLikelihood(mdp, demos))

    path = tmp_path / "fit.pt"
    first = mi.fit_map(posterior(), checkpoint=path, max_steps=3)  # β moved: its value must not fingerprint it
    assert first.status == mi.MAPStatus.MAX_STEPS
    mi.fit_map(posterior(), checkpoint=path, max_steps=6)


def _gapped_panel():
    generator = np.random.default_rng(0)
    rows = []
    for unit in range(30):
        for period in range(12):
            if period not in (4, 8) or unit % 3:  # every third unit loses two periods: three pieces
                rows.append((unit, period, int(generator.integers(5)), int(generator.integers(2))))
    unit, period, state, action = (np.array(column) for column in zip(*rows, strict=True))
    return {"id": unit, "period": period, "state": state, "action": action}


def test_robust_errors_cluster_a_gapped_panel_by_unit():
    demos = mi.Demonstrations.from_table(_gapped_panel())
    assert len(demos) == 30 + 2 * 10 and demos.num_units == 30
    mdp = random_mdp(5, 2, discount=0.9, num_features=2)
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, mi.SoftChoiceLikelihood(mdp, demos))
    results = mi.estimate(posterior, mi.fit_map(posterior), covariance="robust")
    assert results.cluster == "unit" and results.num_clusters == 30 and "clustered by unit" in results.covariance_type
    pieces = results.with_covariance("robust", cluster="trajectory")
    assert pieces.num_clusters == 50
    # by unit = the sandwich with each unit's pieces' scores added
    scores = results._fit.scores
    per_choice = scores.pair_scores[scores.pair_of_choice]
    by_unit = torch.zeros(30, 2, dtype=torch.float64).index_add_(0, scores.unit_of_choice, per_choice)
    bread = results._fit.gaussian.covariance
    torch.testing.assert_close(results.covariance, bread @ (by_unit.T @ by_unit) @ bread, rtol=1e-10, atol=1e-14)
    assert "Clusters:" in str(results) and " 30" in str(results)


def test_units_survive_a_move_and_a_file_and_old_files_still_load(tmp_path):
    demos = mi.Demonstrations.from_table(_gapped_panel())
    assert torch.equal(demos.to("cpu").units, demos.units)
    path = tmp_path / "demos.pt"
    demos.save(path)
    assert torch.equal(mi.Demonstrations.load(path).units, demos.units)
    payload = torch.load(path, weights_only=True)
    del payload["units"], payload["checksum"]
    payload["version"] = 2
    from torch_mapirl._reading import with_checksum

    torch.save(with_checksum(payload), tmp_path / "v2.pt")
    assert torch.equal(mi.Demonstrations.load(tmp_path / "v2.pt").units, torch.arange(len(demos)))
    assert _serialize.VERSION == 3


@pytest.mark.parametrize(
    "units, message",
    [([0, 1], r"shape \(3,\)"), ([0.0, 1.0, 2.0], "units must be integers"), ([0, -1, 2], r"units\[1\] = -1")],
)
def test_bad_units_name_the_rule(units, message):
    with pytest.raises(mi.errors.DemonstrationError, match=message):
        mi.Demonstrations([[0], [1], [2]], [[0], [0], [0]], units=units)
