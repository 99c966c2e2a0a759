"""The public API's boundaries: NumPy everywhere a tensor is, and a named error for every bad argument."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

import torch_mapirl as mi
from tests.helpers import gridworld_problem
from torch_mapirl import envs


@pytest.fixture(scope="module")
def problem():
    mdp, weight, truth, _, demos = gridworld_problem(4, 2, trajectories=3, horizon=10)
    return mdp, weight, truth, demos


def _posterior(problem, prior="gaussian", model=None):
    mdp, _, _, demos = problem
    prior = mi.GaussianPrior(0.0, 0.1) if prior == "gaussian" else prior
    return mi.LogPosterior(model or mi.LinearReward(mdp), prior, mi.BoltzmannLikelihood(mdp, demos, beta=5.0))


def test_numpy_is_accepted_wherever_a_tensor_is_with_the_same_result(problem):
    mdp, weight, truth, demos = problem
    likelihood = mi.BoltzmannLikelihood(mdp, demos, beta=5.0)
    same = [
        (mdp.linear_reward(weight.numpy()), mdp.linear_reward(weight)),
        (likelihood(truth.numpy()), likelihood(truth)),
        (mi.mdp.policy_iteration(mdp, truth.numpy()).policy, mi.mdp.policy_iteration(mdp, truth).policy),
        (mi.OptimalQ(mdp)(truth.numpy()), mi.OptimalQ(mdp)(truth)),
        (mi.GaussianPrior(0.0, 1.0)(weight.numpy()), mi.GaussianPrior(0.0, 1.0)(weight)),
        (
            mi.mdp.policy_evaluation(mdp, truth.numpy(), np.zeros(16, dtype=np.int64)),
            mi.mdp.policy_evaluation(mdp, truth, torch.zeros(16, dtype=torch.int64)),
        ),
    ]
    for from_numpy, from_tensor in same:
        assert torch.equal(from_numpy, from_tensor)
    assert mi.metrics.value_loss(mdp, truth.numpy(), truth.numpy()) == mi.metrics.value_loss(mdp, truth, truth)
    assert mi.metrics.reward_error(weight.numpy(), weight.numpy()) == 0.0


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (
            lambda p: p[0].linear_reward([0.1, 0.2, 0.3, 0.4]),
            mi.errors.MDPTypeError,
            "weight must be a floating torch.Tensor or NumPy array; got list",
        ),
        (lambda p: p[0].linear_reward(torch.zeros(4, dtype=torch.int64)), mi.errors.MDPTypeError, "got torch.int64"),
        (
            lambda p: mi.mdp.policy_iteration(p[0], [0.0] * 16),
            mi.errors.MDPTypeError,
            "reward must be a torch.Tensor or NumPy array; got list",
        ),
        (
            lambda p: mi.mdp.policy_iteration(p[0], p[2], max_iterations=0),
            mi.errors.ArgumentError,
            "max_iterations must be an int >= 1; got 0",
        ),
        (
            lambda p: mi.mdp.value_iteration(p[0], p[2], rtol=float("nan")),
            mi.errors.ArgumentError,
            "rtol must be a finite number >= 0; got nan",
        ),
        (
            lambda p: mi.mdp.value_iteration(p[0], p[2], rtol=-1.0),
            mi.errors.ArgumentError,
            "rtol must be a finite number >= 0; got -1.0",
        ),
        (
            lambda p: mi.mdp.value_iteration(p[0], p[2], max_iterations=0),
            mi.errors.ArgumentError,
            "max_iterations must be an int >= 1",
        ),
        (
            lambda p: mi.mdp.soft_value_iteration(p[0], p[2], rtol=float("inf")),
            mi.errors.ArgumentError,
            "rtol must be a finite number",
        ),
        (
            lambda p: mi.mdp.factorize(torch.zeros(2, 3, dtype=torch.float64)),
            mi.errors.ArgumentError,
            r"matrix must be a square 2-D tensor; got \(2, 3\)",
        ),
        (
            lambda p: envs.GridWorldEnv(size=4, block=2, weights=torch.tensor([float("nan"), 0.0, 0.0, 0.0])),
            mi.errors.ArgumentError,
            r"weights\[0\] = nan is not finite",
        ),
        (
            lambda p: mi.LinearReward(mi.TabularMDP(torch.full((3, 2, 3), 1 / 3, dtype=torch.float64), 0.9)),
            mi.errors.ArgumentError,
            "use TabularReward\\(mdp\\).*to_tabular_mdp\\(env, features=Φ\\)",
        ),
        (
            lambda p: mi.TabularMDP(torch.full((3, 2, 3), 1 / 3, dtype=torch.float64), 0.9).linear_reward(
                torch.zeros(1)
            ),
            mi.errors.MDPValidationError,
            "linear_reward needs features.*to_tabular_mdp",
        ),
    ],
    ids=[
        "weight-list",
        "weight-int",
        "reward-list",
        "pi-max-iterations",
        "vi-rtol-nan",
        "vi-rtol-negative",
        "vi-max-iterations",
        "soft-rtol-inf",
        "factorize-not-square",
        "env-nan-reward",
        "linear-no-features",
        "linear-reward-no-features",
    ],
)
def test_bad_arguments_name_the_argument_and_the_rule(problem, call, error, message):
    with pytest.raises(error, match=message):
        call(problem)


def test_factorize_takes_coo_as_csr():
    matrix = torch.tensor([[2.0, 1.0], [0.0, 4.0]], dtype=torch.float64)
    rhs = torch.tensor([1.0, 2.0], dtype=torch.float64)
    torch.testing.assert_close(mi.mdp.factorize(matrix.to_sparse()).solve(rhs), torch.linalg.solve(matrix, rhs))


def test_fit_map_boundaries(problem):
    mdp, weight, truth, _ = problem
    with pytest.raises(mi.errors.ArgumentError, match="rtol must be a finite number >= 0; got nan"):
        mi.fit_map(_posterior(problem), rtol=float("nan"))
    with pytest.raises(mi.errors.ArgumentError, match="gtol must be a finite number >= 0; got -1"):
        mi.fit_map(_posterior(problem), gtol=-1)

    class Fixed(torch.nn.Module):
        def forward(self):
            return truth

    with pytest.raises(mi.errors.ArgumentError, match=r"reward model \(Fixed\) has no trainable parameters"):
        mi.fit_map(_posterior(problem, model=Fixed()))
    box = mi.UniformPrior(torch.zeros(3), torch.ones(3))
    with pytest.raises(mi.errors.ArgumentError, match="the prior's box low has 3 coordinates but θ has 4"):
        mi.fit_map(_posterior(problem, prior=box))
    with pytest.raises(mi.errors.ArgumentError, match="not the class TensorBoardLogger: pass TensorBoardLogger"):
        mi.fit_map(_posterior(problem), callback=mi.TensorBoardLogger)


def test_log_posterior_with_the_prior_left_out(problem):
    mdp, _, _, demos = problem
    with pytest.raises(
        mi.errors.ArgumentError, match=r"the likelihood was passed as the prior.*LogPosterior\(reward_model, None"
    ):
        mi.LogPosterior(mi.LinearReward(mdp), mi.BoltzmannLikelihood(mdp, demos))


def test_true_weight_on_a_neural_reward_points_to_true_reward(problem, tmp_path):
    mdp, weight, _, _ = problem
    network = torch.nn.Sequential(torch.nn.Linear(2, 1, dtype=torch.float64))
    grid = torch.rand(mdp.num_states, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))

    class Neural(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.network = network

        def forward(self):
            return self.network(grid).squeeze(-1)

    logger = mi.TensorBoardLogger(tmp_path, true_weight=weight)
    with pytest.raises(mi.errors.ArgumentError, match="has no reward_at.*pass true_reward="):
        mi.fit_map(_posterior(problem, model=Neural()), max_steps=2, callback=logger)
    logger.writer.close()


def test_float32_rows_cast_up_are_refused_with_how_to_renormalize():
    rows = torch.rand(3, 2, 3, generator=torch.Generator().manual_seed(1))
    rows = rows / rows.sum(-1, keepdim=True)  # float32: sums are 1 only to ~1e-7
    bad = rows.double()
    bad = torch.where((bad.sum(-1, keepdim=True) - 1).abs() > 1e-10, bad, bad * (1 + 3e-8))
    with pytest.raises(mi.errors.MDPValidationError, match="looks like float32 rounding.*renormalize explicitly"):
        mi.TabularMDP(bad, 0.9)
    fixed = rows.double()
    mi.TabularMDP(fixed / fixed.sum(-1, keepdim=True), 0.9)  # the advice works


def test_a_flat_prior_fit_that_runs_off_says_no_maximum(problem):
    mdp, _, _, demos = problem
    posterior = mi.LogPosterior(mi.LinearReward(mdp), None, mi.BoltzmannLikelihood(mdp, demos, beta=10.0))
    with pytest.warns(mi.errors.NoMaximumWarning, match="no finite MAP exists"):
        result = mi.fit_map(posterior)
    assert result.status == mi.MAPStatus.NO_MAXIMUM
    # a proper prior keeps a maximum: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", mi.errors.NoMaximumWarning)
        result = mi.fit_map(_posterior(problem))
    assert result.status in (mi.MAPStatus.CONVERGED_RTOL, mi.MAPStatus.CONVERGED_GTOL)


def test_overflow_is_named_not_returned_as_nan(problem):
    mdp, _, truth, demos = problem
    with pytest.raises(
        mi.errors.NonFiniteError, match="BoltzmannLikelihood is nan for a finite reward.*beta=1e\\+308.*overflowed"
    ):
        mi.BoltzmannLikelihood(mdp, demos, beta=1e308)(truth)
    with pytest.raises(mi.errors.NonFiniteError, match="ValueLikelihood is -inf for a finite reward.*power=2"):
        mi.ValueLikelihood(mdp, demos, power=2)(truth * 1e200)
    # values near the float64 limit are still solved (a sum of them overflowing is no failure)
    huge = mi.mdp.policy_iteration(mdp, truth * 1e306)
    assert bool(torch.isfinite(huge.values).all())
    assert torch.equal(huge.policy, mi.mdp.policy_iteration(mdp, truth).policy)


def test_a_start_outside_the_box_is_projected_with_one_warning(problem):
    mdp, _, _, demos = problem
    start = torch.zeros(mdp.num_features, dtype=torch.float64)
    start[[2, 3]] = torch.tensor([3.0, -2.0], dtype=torch.float64)
    posterior = mi.LogPosterior(
        mi.LinearReward(mdp, start), mi.UniformPrior(-1.0, 1.0), mi.BoltzmannLikelihood(mdp, demos)
    )
    with pytest.warns(
        UserWarning, match=r"outside the prior's box at 2 coordinate\(s\), first θ\[2\] = 3 outside \[-1, 1\]"
    ) as caught:
        result = mi.fit_map(posterior, max_steps=3)
    assert len([w for w in caught if "outside the prior's box" in str(w.message)]) == 1
    assert caught[0].filename == __file__  # it points at the caller's fit_map line
    assert float(result.weight.abs().max()) <= 1.0
