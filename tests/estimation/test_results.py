"""One fit, many covariances: EstimationResults reads every covariance from one Hessian and one batch of scores."""

from __future__ import annotations

import pytest
import scipy.stats
import torch

import torch_mapirl as mi
from tests.estimation.test_estimate import _all_scores, _choice_model
from tests.helpers import random_mdp
from torch_mapirl.estimation import _scores


@pytest.fixture(scope="module")
def fitted():
    return _choice_model(trajectories=80, seed=3)


def test_every_covariance_comes_from_one_fit_and_one_batch_of_scores(fitted, monkeypatch):
    posterior, result = fitted
    calls = {"laplace": 0, "scores": 0}
    laplace, scores = mi.estimation._estimate.laplace, _scores.choice_scores

    def counted_laplace(*args, **kwargs):
        calls["laplace"] += 1
        return laplace(*args, **kwargs)

    def counted_scores(*args, **kwargs):
        calls["scores"] += 1
        return scores(*args, **kwargs)

    monkeypatch.setattr(mi.estimation._estimate, "laplace", counted_laplace)
    monkeypatch.setattr(mi.estimation._results, "choice_scores", counted_scores)
    results = mi.estimate(posterior, result)
    robust, opg = results.with_covariance("robust"), results.with_covariance("opg", cluster=None)
    alone = results.cov("robust", cluster=None)
    assert calls == {"laplace": 1, "scores": 1}
    # the same numbers as a fresh estimate of each kind
    monkeypatch.undo()
    for view, kind, cluster in ((robust, "robust", "unit"), (opg, "opg", None)):
        fresh = mi.estimate(posterior, result, covariance=kind, cluster=cluster)
        torch.testing.assert_close(view.covariance, fresh.covariance, rtol=1e-9, atol=1e-15)  # a fresh fit: warm starts
        assert view.covariance_type == fresh.covariance_type and view.num_clusters == fresh.num_clusters
    torch.testing.assert_close(alone, mi.estimate(posterior, result, covariance="robust", cluster=None).covariance)
    assert results.cov() is results.covariance and results.kind == "observed"
    assert results.params is results.theta and torch.equal(results.bse, results.standard_errors)  # statsmodels' names


def test_batched_soft_choice_scores_equal_one_backward_pass_per_choice(fitted):
    posterior, result = fitted
    space = mi.inference.parameter_space(posterior)
    theta = result.weight.detach().reshape(-1)
    batched = _scores.choice_scores(posterior, space, theta)
    brute = _all_scores(posterior, theta.clone().requires_grad_(True))
    torch.testing.assert_close(batched.pair_scores[batched.pair_of_choice], brute, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("reward", ["linear", "tabular_state"])
def test_batched_boltzmann_scores_equal_one_backward_pass_per_pair(reward):
    generator = torch.Generator().manual_seed(4)
    mdp = random_mdp(6, 3, generator=generator, num_features=2)
    demos = mi.Demonstrations.sample(mdp, torch.full((6, 3), 1 / 3, dtype=torch.float64), 12, 8, generator)
    model = mi.LinearReward(mdp) if reward == "linear" else mi.TabularReward(6)
    with torch.no_grad():
        next(model.parameters()).copy_(torch.randn(next(model.parameters()).shape, generator=generator))
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=2.0)
    posterior = mi.LogPosterior(model, None, likelihood)
    space = mi.inference.parameter_space(posterior)
    theta = torch.cat([p.detach().reshape(-1) for p in model.parameters()])
    batched = _scores.choice_scores(posterior, space, theta)
    point = theta.clone().requires_grad_(True)
    log_policy = likelihood.log_choice_probabilities(_scores.reward_at(posterior, space, point)).reshape(-1)
    pairs = (demos.states[demos.mask] * 3 + demos.actions[demos.mask]).unique()
    brute = torch.stack([torch.autograd.grad(log_policy[k], point, retain_graph=True)[0] for k in pairs.tolist()])
    torch.testing.assert_close(batched.pair_scores, brute, rtol=1e-10, atol=1e-12)


def test_the_wald_test_is_the_squared_z_for_one_restriction_and_chi_square_for_several(fitted):
    posterior, result = fitted
    results = mi.estimate(posterior, result).with_covariance("robust")
    one = results.wald_test([1.0, 0.0])
    assert one.df == 1 and one.statistic == pytest.approx(float(results.z_values[0]) ** 2, rel=1e-10)
    assert one.p_value == pytest.approx(float(results.p_values[0]), rel=1e-8)
    restrictions = torch.tensor([[1.0, 1.0], [1.0, -2.0]], dtype=torch.float64)
    values = torch.tensor([0.5, 2.0], dtype=torch.float64)
    both = results.wald_test(restrictions, values)
    gap = restrictions @ results.theta - values
    expected = float(gap @ torch.linalg.solve(restrictions @ results.covariance @ restrictions.T, gap))
    assert both.df == 2 and both.statistic == pytest.approx(expected, rel=1e-10)
    assert both.p_value == pytest.approx(scipy.stats.chi2.sf(expected, 2), rel=1e-8)
    assert "robust" in both.covariance_type and "chi2(2)" in str(both)


def test_bad_wald_restrictions_name_the_rule(fitted):
    posterior, result = fitted
    results = mi.estimate(posterior, result)
    with pytest.raises(mi.errors.ArgumentError, match=r"restrictions must be \(r, 2\) or \(2,\); got shape \(1, 3\)"):
        results.wald_test([[1.0, 0.0, 0.0]])
    with pytest.raises(mi.errors.ArgumentError, match="values must hold 1 numbers, one per restriction; got 2"):
        results.wald_test([1.0, 0.0], [0.0, 1.0])
    with pytest.raises(mi.errors.ArgumentError, match=r"restrictions must be finite; got nan at \(0, 1\)"):
        results.wald_test([[1.0, float("nan")]])
    with pytest.raises(mi.errors.NotPositiveDefiniteError, match="linearly dependent"):
        results.wald_test([[1.0, 1.0], [2.0, 2.0]])
    with pytest.raises(mi.errors.ArgumentError, match="covariance must be one of"):
        results.cov("hc3")
